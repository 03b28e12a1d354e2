"""The own stills' direct reading (`protocol.model.direct_reading`): learned from the photo sets.

    python -m lab.model.direct_reading [--model protocol/model] [--cache out/model_cache]

The reading is a multinomial logistic regression (`lab.model.baseline.softmax_regression`, C =
0.1, the baseline's, not searched) on the own-measured FAPs, standardised on the training photos.
Its targets are the build's: each expression photo's soft label where the set has one (tcce_dev's
observer shares), else its label; each calm photo the uniform (neutral on the wire), so a calm
face reads calm by this reading too.  `lab.model.build.fit_model` learns it with the rest of the
model and `held_out_weights` fits its exponent together with the still weight.

The command adds it to an existing model without relearning anything else (its BN file stays
byte-identical): the reading on every own-measured photo of the three sets, the still weight and
the exponent on the build's person-disjoint folds, the own nodes of each fold learned as the build
learns them (they do not depend on the generic nodes, so the folds' own probabilities are the
build's).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from lab.model.baseline import softmax_regression, standardisation, standardise
from lab.model.data import FapTable
from protocol.model.direct_reading import DirectReading
from protocol.model.structure import MEASURE_KEYS

C = 0.1
DOC = ("P_direct(Theta | FAPs) of a still measured against the person's calm photo: softmax(((x - mean) / "
       "scale) @ weights[:-1] + weights[-1]), x = the FAPs of keys (unobserved: the mean); the still's posterior "
       "is proportional to the BN's likelihood ** evidence.weight * P_direct ** exponent (lab.model.direct_reading).")


def targets(table: FapTable) -> tuple[np.ndarray, np.ndarray]:
    """(rows, (m, 6) targets) of the rows a reading learns from: expression photos (their soft
    label where the set has one, else one-hot) and calm photos (the uniform)."""
    theta = table.theta_index()
    rows, expr = (theta >= 0) | table.calm_mask(), theta >= 0
    out = np.full((len(table), 6), 1.0 / 6.0)
    if table.soft is not None:
        out[expr] = table.soft[expr] / table.soft[expr].sum(axis=1, keepdims=True)
    else:
        out[expr] = np.eye(6)[theta[expr]]
    return rows, out[rows]


def fit_regression(table: FapTable, x: np.ndarray):
    """(kept columns, mean, sd, (d + 1, 6) weights) of the regression on `table`'s photos, whose
    inputs are the rows of `x` (columns never measured there left out; `targets`)."""
    rows, target = targets(table)
    keep, mean, sd = standardisation(x[rows])
    return keep, mean, sd, softmax_regression(standardise(x[rows], keep, mean, sd), target, C)


def learn_direct_reading(own: FapTable, exponent: float = 1.0) -> DirectReading:
    """The reading learned on `own`'s photos."""
    keep, mean, sd, weights = fit_regression(own, own.values)
    return DirectReading([k for k, used in zip(MEASURE_KEYS, keep) if used], mean, sd, weights, exponent, DOC)


def add_to(model, own: FapTable, strength: float, iterations: int):
    """`model` with a direct reading learned on `own` and the own still weight refitted with its exponent."""
    from lab.model.build import fit_model, held_out_weights, with_still_weights
    from lab.model.prior import expert_model

    start = expert_model()
    own_weights, _ = held_out_weights(
        own, None, lambda o, g: fit_model(o, None, start, strength=strength, iterations=iterations))
    return with_still_weights(model.replace(direct_reading=learn_direct_reading(own)), own_weights, None)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.direct_reading", description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=None, help="the model directory to add it to (default: the committed one)")
    ap.add_argument("--cache", type=Path, default=Path("out/model_cache"))
    args = ap.parse_args(argv)
    from lab.model.build import ITERATIONS, _tables
    from lab.model.data import DataError
    from lab.model.learn import PRIOR_STRENGTH
    from lab.shared_data import shared_data_root
    from protocol.model.model import DEFAULT_DIR, ExpressionModel, ModelError

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    root = shared_data_root()
    if root is None:
        print("direct_reading: ../shared/data is absent (the photo sets live there)", file=sys.stderr)
        return 2
    directory = args.model or DEFAULT_DIR
    try:
        model = add_to(ExpressionModel.load(directory), _tables(root, args.cache, "own"), PRIOR_STRENGTH, ITERATIONS)
        model.save(directory)
    except (DataError, ModelError, OSError) as exc:
        print(f"direct_reading: {exc}", file=sys.stderr)
        return 2
    reading = model.direct_reading
    print(f"wrote {directory}: still weight {model.evidence_weight:g}, direct reading ** {reading.exponent:g} "
          f"({len(reading.keys)} FAPs); fingerprint {model.fingerprint.hex()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
