"""The stills' direct readings (`protocol.model.direct_reading`): learned from the photo sets.

    python -m lab.model.direct_reading [--model protocol/model] [--cache out/model_cache]

The reading is a multinomial logistic regression (`lab.model.baseline.softmax_regression`, C =
0.1, the baseline's, not searched) on the own-measured FAPs and the extra measures beside them
(`protocol.facs.EXTRA_MEASURES`: the inner lip and more, which the BN has no node for), standardised
on the training photos.
Its targets are the build's: each expression photo's soft label where the set has one (tcce_dev's
observer shares), else its label; each calm photo the uniform (neutral on the wire), so a calm
face reads calm by this reading too.  `lab.model.build.fit_model` learns it with the rest of the
model and `held_out_weights` fits its exponent together with the still weight.

The generic stills' reading (`learn_generic_direct_reading`) is the same regression on the FAPs
measured against the generic face and the 30 blendshape scores the own estimate reads
(`lab.model.own_estimate.BLENDSHAPES`), with calm as a seventh class (calm photos one-hot on it):
such a calm face measures its resting offsets, not zeros, so the reading must say it is calm
rather than spread six probabilities over it (why: `protocol.model.direct_reading`).

The command adds both to an existing model without relearning anything else (its BN file stays
byte-identical): each reading on every photo of the three sets measured its way, the still weights
and the exponents on the build's person-disjoint folds, each fold's nodes learned as the build
learns them.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from lab.model.baseline import softmax_regression, standardisation, standardise
from lab.model.data import DataError, FapTable
from lab.model.own_estimate import BLENDSHAPES
from protocol.model.direct_reading import DirectReading
from protocol.facs import EXTRA_KEYS
from protocol.model.structure import MEASURE_KEYS

C = 0.1
DOC = ("P_direct(Theta | FAPs) of a still measured against the person's calm photo: softmax(((x - mean) / "
       "scale) @ weights[:-1] + weights[-1]), x = the FAPs of keys then the measures of extras (unobserved: the "
       "mean); the still's posterior "
       "is proportional to the BN's likelihood ** evidence.weight * P_direct ** exponent (lab.model.direct_reading).")
GENERIC_DOC = ("P_direct(Theta, calm | FAPs, blendshapes) of a still measured against the generic face: softmax(((x - "
               "mean) / scale) @ weights[:-1] + weights[-1]) over the six expressions and calm, x = the FAPs of keys "
               "then the scores of blendshapes (unobserved: the mean); the still's posterior is c * uniform + (1 - c) "
               "* (the BN's likelihood ** evidence.generic_weight * P_direct(Theta) ** exponent, normalised), c = "
               "P_direct(calm) (lab.model.direct_reading).")


def targets(table: FapTable, calm_class: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(rows, (m, 6) targets) of the rows a reading learns from: expression photos (their soft
    label where the set has one, else one-hot) and calm photos (the uniform; with ``calm_class``,
    (m, 7) targets and calm photos one-hot on the seventh)."""
    theta = table.theta_index()
    rows, expr = (theta >= 0) | table.calm_mask(), theta >= 0
    out = np.full((len(table), 6), 1.0 / 6.0)
    if table.soft is not None:
        out[expr] = table.soft[expr] / table.soft[expr].sum(axis=1, keepdims=True)
    else:
        out[expr] = np.eye(6)[theta[expr]]
    if calm_class:
        out = np.hstack([np.where(expr[:, None], out, 0.0), (~expr)[:, None].astype(np.float64)])
    return rows, out[rows]


def fit_regression(table: FapTable, x: np.ndarray, calm_class: bool = False):
    """(kept columns, mean, sd, (d + 1, 6 or 7) weights) of the regression on `table`'s photos, whose
    inputs are the rows of `x` (columns never measured there left out; `targets`)."""
    rows, target = targets(table, calm_class)
    keep, mean, sd = standardisation(x[rows])
    return keep, mean, sd, softmax_regression(standardise(x[rows], keep, mean, sd), target, C)


def learn_direct_reading(own: FapTable, exponent: float = 1.0, *, extras: bool = True) -> DirectReading:
    """The own stills' reading learned on `own`'s photos (an extra measure the photos never give is
    left out; ``extras=False``: the FAPs alone, the recipe before them, for `lab.model.trials`)."""
    x = np.hstack([own.values, own.extra_columns()]) if extras else own.values
    keep, mean, sd, weights = fit_regression(own, x)
    n = len(MEASURE_KEYS)
    return DirectReading([k for k, used in zip(MEASURE_KEYS, keep[:n]) if used], mean, sd, weights, exponent, DOC,
                         extras=[k for k, used in zip(EXTRA_KEYS, keep[n:]) if used])


def generic_inputs(table: FapTable, blendshapes: tuple[str, ...] = BLENDSHAPES, extras: bool = False) -> np.ndarray:
    """The generic reading's inputs: the FAPs, the extra measures (with ``extras``), then the
    blendshape scores (`blendshapes` order), as `DirectReading` reads them."""
    return np.hstack([table.values, *([table.extra_columns()] if extras else []), table.blendshape_columns(blendshapes)])


def learn_generic_direct_reading(generic: FapTable, exponent: float = 1.0, *, calm_class: bool = True,
                                 blendshapes: tuple[str, ...] = BLENDSHAPES, extras: bool = False) -> DirectReading:
    """The generic stills' reading (six expressions and calm) learned on `generic`'s photos; every
    blendshape is kept (a score the photos never give is standardised to 0 and reads nothing).
    ``calm_class`` / ``blendshapes`` / ``extras``: the shipped recipe's; other values for research
    (`lab.model.regression_product`, `lab.model.calm_gate`, `lab.model.trials`).  Why not the extra
    measures: against the generic face they measure each mouth's resting shape too, and read so they
    lost on the sets the reading never saw (`trials generic-extras`, lab/model/README.md)."""
    keep, mean, sd, weights = fit_regression(generic, generic_inputs(generic, blendshapes, extras), calm_class)
    n, m = len(MEASURE_KEYS), len(EXTRA_KEYS) if extras else 0
    if not keep[n + m:].all():
        raise DataError("generic direct reading: the photos lack blendshape scores (measure them with --blendshapes)")
    return DirectReading([k for k, used in zip(MEASURE_KEYS, keep[:n]) if used], mean, sd, weights, exponent,
                         GENERIC_DOC, blendshapes, [k for k, used in zip(EXTRA_KEYS[:m], keep[n:n + m]) if used])


def add_to(model, own: FapTable, generic: FapTable, strength: float, iterations: int):
    """`model` with both direct readings learned on `own` / `generic` and both still weights refitted with their exponents."""
    from lab.model.build import fit_model, held_out_weights, with_still_weights
    from lab.model.prior import expert_model

    start = expert_model()
    own_weights, generic_weights = held_out_weights(
        own, generic, lambda o, g: fit_model(o, g, start, strength=strength, iterations=iterations))
    readings = model.replace(direct_reading=learn_direct_reading(own),
                             generic_direct_reading=learn_generic_direct_reading(generic))
    return with_still_weights(readings, own_weights, generic_weights)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.direct_reading", description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=None, help="the model directory to add it to (default: the committed one)")
    ap.add_argument("--cache", type=Path, default=Path("out/model_cache"))
    args = ap.parse_args(argv)
    from lab.model.build import ITERATIONS, _tables
    from lab.model.learn import PRIOR_STRENGTH
    from lab.shared_data import shared_data_or_say
    from protocol.model.model import DEFAULT_DIR, ExpressionModel, ModelError

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    root = shared_data_or_say("direct_reading")
    if root is None:
        return 2
    directory = args.model or DEFAULT_DIR
    try:
        model = add_to(ExpressionModel.load(directory), _tables(root, args.cache, "own"),
                       _tables(root, args.cache, "generic"), PRIOR_STRENGTH, ITERATIONS)
        model.save(directory)
    except (DataError, ModelError, OSError) as exc:
        print(f"direct_reading: {exc}", file=sys.stderr)
        return 2
    own, generic = model.direct_reading, model.generic_direct_reading
    print(f"wrote {directory}: own stills: still weight {model.evidence_weight:g}, direct reading ** {own.exponent:g} "
          f"({len(own.keys)} FAPs); generic stills: still weight {model.still_weight('generic'):g}, direct reading ** "
          f"{generic.exponent:g} ({len(generic.keys)} FAPs, {len(generic.blendshapes)} blendshapes, calm); "
          f"fingerprint {model.fingerprint.hex()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
