"""``python -m lab.model.build``: regenerate the committed model files from the data, in one command.

    python -m lab.model.build [--out protocol/model] [--cache out/model_cache]

1. The photo sets of ``../shared/data`` (`lab.model.datasets`: tcce_dev, CK+, yalefaces), each
   photo measured by the shipped analyzer against the same person's calm photo.
2. The CPTs, cut points and f_max learned on all of them (`lab.model.learn.learn`, from the
   expert prior `lab.model.prior`; tcce_dev's photos with the observers' shares as label, calm
   photos as observations of the FAP tables' no-AU row).
3. The still-photo evidence weight: temperature scaling (`lab.model.evaluate.fit_evidence_weight`)
   of held-out probabilities, FOLDS folds of whole people over all sets.
4. The DBN transition and the synthesis gains from the CK+ sequences (`lab.model.dynamics`).

Without the data (``--prior``): the expert prior alone.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from lab.model.data import DataError, FapTable
from lab.model.learn import PRIOR_STRENGTH, learn
from lab.model.prior import expert_model
from protocol.model.model import DEFAULT_DIR, ExpressionModel, ModelError

log = logging.getLogger(__name__)

SETS = ("tcce", "ckplus", "yale")
FOLDS = 5
ITERATIONS = 30


def person_folds(table: FapTable, folds: int) -> np.ndarray:
    """(n,) fold index per row, whole people per fold (sorted, dealt round-robin)."""
    people = sorted({p for p in table.performers})
    fold_of = {p: i % folds for i, p in enumerate(people)}
    return np.array([fold_of[p] for p in table.performers])


def held_out_weight(data: FapTable, fit, folds: int = FOLDS) -> tuple[float, str]:
    """The still weight fitted on held-out probabilities of `folds` person-disjoint folds."""
    from lab.model.evaluate import fit_evidence_weight
    from lab.model.heldout import still_posteriors

    fold = person_folds(data, folds)
    theta = data.theta_index()
    y, p = [], []
    for k in range(folds):
        model = fit(data.subset(fold != k)).replace(evidence_weight=1.0)
        test = data.subset((fold == k) & (theta >= 0))
        y.append(test.theta_index())
        p.append(still_posteriors(model, test))
    w, at_w, at_1 = fit_evidence_weight(np.concatenate(y), np.concatenate(p))
    return w, (f"temperature scaling (max mean log P(label)) of held-out stills, {folds} person-disjoint "
               f"folds over {', '.join(SETS)} (mean log P(label) {at_w:.3f}; {at_1:.3f} at weight 1)")


def learn_all(root: Path, cache: Path, strength: float = PRIOR_STRENGTH,
              iterations: int = ITERATIONS) -> ExpressionModel:
    from lab.model.datasets import load_set
    from lab.model.heldout import concat

    tables = []
    for name in SETS:
        t = load_set(name, "own", cache, root).table
        t.performers = [f"{name}:{p}" for p in t.performers]
        tables.append(t)
    data = concat(tables)
    note = "the photo sets " + ", ".join(SETS) + " (lab.model.datasets, own neutral)"
    start = expert_model()

    def fit(d: FapTable) -> ExpressionModel:
        return learn(d, start, iterations=iterations, strength=strength, source_note=note)[0]

    w, why = held_out_weight(data, fit)
    log.info("still evidence weight %s", why)
    return learn(data, start, iterations=iterations, strength=strength, source_note=note,
                 evidence_weight=w, evidence_note=why)[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.model.build", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(DEFAULT_DIR), help="directory for the model pair (default: the package)")
    parser.add_argument("--cache", default="out/model_cache", help="the analyzer's CSVs of the photo sets")
    parser.add_argument("--sequence-cache", default="out/sequences", help="the analyzer's CSVs of the CK+ sequences")
    parser.add_argument("--strength", type=float, default=PRIOR_STRENGTH, help="Dirichlet pseudo-counts per CPT row")
    parser.add_argument("--prior", action="store_true", help="write the expert prior alone (no data)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.prior:
        model = expert_model()
        bif, js = model.save(args.out)
        print(f"wrote {bif} and {js} (expert prior); fingerprint {model.fingerprint.hex()}")
        return 0
    from lab.shared_data import shared_data_root

    root = shared_data_root()
    if root is None:
        print("build: ../shared/data is absent; `--prior` writes the expert prior alone", file=sys.stderr)
        return 2
    try:
        model = learn_all(root, Path(args.cache), args.strength)
    except (DataError, ModelError, OSError) as exc:
        print(f"build: {exc}", file=sys.stderr)
        return 2
    model.save(args.out)
    from lab.model import dynamics

    return dynamics.main(["--labels", str(root / "ckplus_dev" / "sequences" / "labels.tsv"), "--model", args.out,
                          "--out", args.out, "--cache", args.sequence_cache])


if __name__ == "__main__":
    sys.exit(main())
