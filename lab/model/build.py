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
   sets, each mode on its own nodes, together with the exponent of its direct reading
   (`lab.model.direct_reading`, `lab.model.evaluate.fit_product_weights`).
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
from lab.model.direct_reading import learn_direct_reading, learn_generic_direct_reading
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
              own_estimate: bool = True, direct: bool = True) -> ExpressionModel:
    """The learning recipe: everything but the evidence weights and the dynamics.  ``own_alpha``
    / ``generic_alpha``: the discriminative refinement of the own nodes and hidden layer (None: off,
    measured and not adopted, `lab.model.trials`) / of the generic nodes (None: EM alone);
    ``own_estimate``: learn the generic stills' second reading (`lab.model.own_estimate`; False: the
    generic FAP nodes alone read them); ``direct``: learn the stills' direct readings
    (`lab.model.direct_reading`, the generic one beside the own estimate, whose blendshapes it reads;
    their exponents are fitted with the still weights, `held_out_weights`)."""
    model = learn(own, start, iterations=iterations, strength=strength, source_note=NOTE.format("own"))[0]
    if own_alpha is not None:
        model = refine_on(model, own, alpha=own_alpha)
    if generic is not None:
        model = learn_generic(model, generic, start, iterations=iterations, strength=strength,
                              source_note=NOTE.format("generic"), discriminative_alpha=generic_alpha)
        if own_estimate:
            model = model.replace(own_estimate=learn_own_estimate(own, generic))
        if own_estimate and direct:
            model = model.replace(generic_direct_reading=learn_generic_direct_reading(generic))
    if direct:
        model = model.replace(direct_reading=learn_direct_reading(own))
    return model


def person_folds(own: list[str], generic: list[str], folds: int) -> dict[str, int]:
    """Fold of each person: whole people per fold, dealt round-robin in sorted order; the
    people with own-measured photos first (so the own folds are the own-only build's), then
    those with generic-measured photos only (no calm photo of them)."""
    people = sorted(set(own)) + sorted(set(generic) - set(own))
    return {p: i % folds for i, p in enumerate(people)}


def held_out_weights(own: FapTable, generic: FapTable | None, fit, folds: int = FOLDS, over: str = ", ".join(SETS)):
    """The still weights, fitted on held-out probabilities of `folds` person-disjoint folds
    (expression and calm photos, `lab.model.evaluate`): (a, b, provenance) of the own stills and of
    the generic ones (None without `generic`): the still weight and the direct reading's exponent,
    b None where the model has no such reading.  ``over``: the sets the photos are of, for the
    provenance."""
    from lab.model.heldout import direct_posteriors, still_posteriors, untempered

    fold_of = person_folds(own.performers, [] if generic is None else generic.performers, folds)
    tables = {"own": own} if generic is None else {"own": own, "generic": generic}
    held = {m: {"y": [], "p": [], "calm": [], "q": [], "q_calm": [], "c": [], "c_calm": []} for m in tables}
    for k in range(folds):
        split = {m: np.array([fold_of[p] == k for p in t.performers]) for m, t in tables.items()}
        model = fit(own.subset(~split["own"]), None if generic is None else generic.subset(~split["generic"]))
        for mode, table in tables.items():
            test = table.subset(split[mode])
            theta, p = test.theta_index(), still_posteriors(untempered(model), test, mode)
            for key, rows in (("y", theta[theta >= 0]), ("p", p[theta >= 0]), ("calm", p[test.calm_mask()])):
                held[mode][key].append(rows)
            direct = direct_posteriors(model, test, mode)
            for q, (key, key_calm) in zip(direct or (), (("q", "q_calm"), ("c", "c_calm"))):
                if q is not None:
                    held[mode][key].append(q[theta >= 0])
                    held[mode][key_calm].append(q[test.calm_mask()])
    return _fitted_weights(held["own"], "own", folds, over), (
        None if generic is None else _fitted_weights(held["generic"], "generic", folds, over))


def _fitted_weights(held: dict, mode: str, folds: int, over: str) -> tuple[float, float | None, str]:
    """(a, b, provenance) from one mode's held-out probabilities (b None: no direct reading)."""
    from lab.model.evaluate import fit_evidence_weight, fit_product_weights

    y, p, calm = (np.concatenate(held[k]) for k in ("y", "p", "calm"))
    against = "the person's calm photo" if mode == "own" else "the generic face"
    how = (f"(max mean log score: P(label) of {len(y)} expression photos, the uniform on {len(calm)} calm ones) "
           f"of held-out stills measured against {against}, {folds} person-disjoint folds over {over}")
    if held["q"]:
        gates = [np.concatenate(held[k]) if held[k] else None for k in ("c", "c_calm")]
        a, b, at = fit_product_weights(y, p, calm, np.concatenate(held["q"]), np.concatenate(held["q_calm"]), *gates)
        gated = ", gated by its calm probability" if held["c"] else ""
        return a, b, f"the still weight and the direct reading's exponent together{gated}, {how} ({at:.3f})"
    w, at_w, at_1 = fit_evidence_weight(y, p, calm)
    return w, None, f"temperature scaling {how} ({at_w:.3f}; {at_1:.3f} at weight 1)"


def with_still_weights(model: ExpressionModel, own_weights: tuple, generic_weights: tuple | None) -> ExpressionModel:
    """`model` with the weights `held_out_weights` fitted, and their provenance."""
    changes, prov = {}, dict(model.provenance)
    names = {"own": ("evidence_weight", "direct_reading"), "generic": ("generic_evidence_weight", "generic_direct_reading")}
    for mode, weights in (("own", own_weights), ("generic", generic_weights)):
        if weights is None:
            continue
        (a, b, why), (weight_name, reading_name) = weights, names[mode]
        changes[weight_name] = a
        prov[weight_name] = f"{a:g}: {why}"
        if b is not None:
            changes[reading_name] = getattr(model, reading_name).replace(exponent=b)
            prov[reading_name] = f"exponent {b:g}: {why}"
    return model.replace(provenance=prov, **changes)


def _tables(root: Path, cache: Path, mode: str) -> FapTable:
    from lab.model.datasets import load_set
    from lab.model.heldout import concat

    tables = []
    for name in SETS:
        t = load_set(name, mode, cache, root).table
        tables.append(FapTable(t.values, t.labels, [f"{name}:{p}" for p in t.performers], t.sources, t.soft,
                               t.blendshapes, t.extras))
    return concat(tables)


def learn_all(root: Path, cache: Path, strength: float = PRIOR_STRENGTH) -> ExpressionModel:
    own, generic = _tables(root, cache, "own"), _tables(root, cache, "generic")
    start = expert_model()

    def fit(o: FapTable, g: FapTable) -> ExpressionModel:
        return fit_model(o, g, start, strength=strength)

    own_weights, generic_weights = held_out_weights(own, generic, fit)
    log.info("still evidence weights: own %s; generic %s", own_weights, generic_weights)
    return with_still_weights(fit(own, generic), own_weights, generic_weights)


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
