"""``python -m lab.model.build``: regenerate the committed model files from the data, in one command.

    python -m lab.model.build [--out protocol/model] [--cache out/model_cache]

1. The photo sets of ``../shared/data`` (`lab.model.datasets`: tcce_dev, CK+, yalefaces), each
   photo measured by the shipped analyzer against the same person's calm photo ("own") and
   against the generic face ("generic").
2. `fit_model` on all of them: the own FAP nodes, cut points, f_max and the hidden layer
   (`lab.model.learn.learn` from the expert prior `lab.model.prior`; tcce_dev's photos with
   the observers' shares as label, calm photos on the FAP tables' no-AU rows), then the
   generic FAP nodes under that hidden layer (`lab.model.learn.learn_generic`).
3. The two still-photo evidence weights: temperature scaling (`lab.model.evaluate.fit_evidence_weight`)
   of held-out probabilities of expression and calm photos, FOLDS folds of whole people over all
   sets, each mode on its own nodes.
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
from lab.model.discriminative import ALPHA as DISCRIMINATIVE_ALPHA
from lab.model.discriminative import refine_on
from lab.model.learn import PRIOR_STRENGTH, learn, learn_generic
from lab.model.own_estimate import learn_own_estimate
from lab.model.prior import expert_model
from protocol.model.model import DEFAULT_DIR, ExpressionModel, ModelError

log = logging.getLogger(__name__)

SETS = ("tcce", "ckplus", "yale")
FOLDS = 5
ITERATIONS = 30
NOTE = "the photo sets " + ", ".join(SETS) + " (lab.model.datasets, {} neutral)"


def fit_model(own: FapTable, generic: FapTable | None, start: ExpressionModel, *,
              strength: float = PRIOR_STRENGTH, iterations: int = ITERATIONS,
              own_alpha: float | None = None, generic_alpha: float | None = DISCRIMINATIVE_ALPHA,
              own_estimate: bool = True) -> ExpressionModel:
    """The learning recipe: everything but the evidence weights and the dynamics.  ``own_alpha``
    / ``generic_alpha``: the discriminative refinement of the own nodes and hidden layer (None: off,
    measured and not adopted, `lab.model.trials`) / of the generic nodes (None: EM alone);
    ``own_estimate``: learn the generic stills' second reading (`lab.model.own_estimate`; False: the
    generic FAP nodes alone read them)."""
    model = learn(own, start, iterations=iterations, strength=strength, source_note=NOTE.format("own"))[0]
    if own_alpha is not None:
        model = refine_on(model, own, alpha=own_alpha)
    if generic is not None:
        model = learn_generic(model, generic, start, iterations=iterations, strength=strength,
                              source_note=NOTE.format("generic"), discriminative_alpha=generic_alpha)
        if own_estimate:
            model = model.replace(own_estimate=learn_own_estimate(own, generic))
    return model


def person_folds(own: list[str], generic: list[str], folds: int) -> dict[str, int]:
    """Fold of each person: whole people per fold, dealt round-robin in sorted order; the
    people with own-measured photos first (so the own folds are the own-only build's), then
    those with generic-measured photos only (no calm photo of them)."""
    people = sorted(set(own)) + sorted(set(generic) - set(own))
    return {p: i % folds for i, p in enumerate(people)}


def held_out_weights(own: FapTable, generic: FapTable, fit, folds: int = FOLDS) -> tuple[tuple[float, str], ...]:
    """(weight, provenance) of the own and the generic still weight, each fitted on held-out
    probabilities (read by its own FAP nodes) of `folds` person-disjoint folds: expression and
    calm photos (`fit_evidence_weight`)."""
    from lab.model.evaluate import fit_evidence_weight
    from lab.model.heldout import still_posteriors

    fold_of = person_folds(own.performers, generic.performers, folds)
    tables = {"own": own, "generic": generic}
    held = {m: {"y": [], "p": [], "calm": []} for m in tables}
    for k in range(folds):
        split = {m: np.array([fold_of[p] == k for p in t.performers]) for m, t in tables.items()}
        model = fit(own.subset(~split["own"]), generic.subset(~split["generic"]))
        model = model.replace(evidence_weight=1.0, generic_evidence_weight=None)
        for mode, table in tables.items():
            test = table.subset(split[mode])
            theta, p = test.theta_index(), still_posteriors(model, test, mode)
            held[mode]["y"].append(theta[theta >= 0])
            held[mode]["p"].append(p[theta >= 0])
            held[mode]["calm"].append(p[test.calm_mask()])
    out = []
    for mode in ("own", "generic"):
        y, p, calm = (np.concatenate(held[mode][k]) for k in ("y", "p", "calm"))
        w, at_w, at_1 = fit_evidence_weight(y, p, calm)
        against = "the person's calm photo" if mode == "own" else "the generic face"
        out.append((w, f"temperature scaling (max mean log score: P(label) of {len(y)} expression photos, the uniform "
                       f"on {len(calm)} calm ones) of held-out stills measured against {against}, {folds} "
                       f"person-disjoint folds over {', '.join(SETS)} ({at_w:.3f}; {at_1:.3f} at weight 1)"))
    return tuple(out)


def _tables(root: Path, cache: Path, mode: str) -> FapTable:
    from lab.model.datasets import load_set
    from lab.model.heldout import concat

    tables = []
    for name in SETS:
        t = load_set(name, mode, cache, root).table
        tables.append(FapTable(t.values, t.labels, [f"{name}:{p}" for p in t.performers], t.sources, t.soft,
                               t.blendshapes))
    return concat(tables)


def learn_all(root: Path, cache: Path, strength: float = PRIOR_STRENGTH) -> ExpressionModel:
    own, generic = _tables(root, cache, "own"), _tables(root, cache, "generic")
    start = expert_model()

    def fit(o: FapTable, g: FapTable) -> ExpressionModel:
        return fit_model(o, g, start, strength=strength)

    (w_own, why_own), (w_gen, why_gen) = held_out_weights(own, generic, fit)
    log.info("still evidence weights: own %s; generic %s", why_own, why_gen)
    model = fit(own, generic)
    prov = dict(model.provenance, evidence_weight=f"{w_own:g}: {why_own}", generic_evidence_weight=f"{w_gen:g}: {why_gen}")
    return model.replace(evidence_weight=w_own, generic_evidence_weight=w_gen, provenance=prov)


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
