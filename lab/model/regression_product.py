"""Each reading of a still alone, and their product: the comparison behind the own stills' direct reading.

    python -m lab.model.regression_product [tcce ckplus yale] [--neutral own|generic] [--cross]

The BN's reading, a logistic regression's on the same measurements, and P proportional to P_BN ** a *
P_regression ** b.  With the own neutral the regression is the direct reading the model ships
(`lab.model.direct_reading`: the build's targets, observer shares and calm photos as the uniform);
with ``--neutral generic`` it also reads the 30 FACS blendshapes beside the FAPs
(`lab.model.own_estimate.BLENDSHAPES`) as six classes, without a calm gate: what was measured before
the shipped generic reading (`lab.model.direct_reading.learn_generic_direct_reading`: a seventh class,
calm, whose probability mixes the uniform in), and read calm faces too sure.  Within a set, leave-one-subject-out (the build's recipe trained
on every other person of the three sets, `lab.model.heldout`), each person's (a, b) chosen on every
other person's held-out probabilities (`lab.model.both_readings`' objective).  ``--cross``: learned
on whole sets, scored on another, at the weights the within-set rows chose.  Figures:
lab/model/README.md ("The BN times a regression").
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

from lab.model.both_readings import WEIGHTS, combined, format_row, held_out
from lab.model.data import FapTable
from lab.model.direct_reading import learn_direct_reading, learn_generic_direct_reading
from lab.model.heldout import SETS, concat, reading_posteriors, recipe, still_posteriors, training_tables, untempered
from lab.model.own_estimate import BLENDSHAPES

REGRESSION_WEIGHTS = np.round(np.arange(0.0, 2.0001, 0.1), 2)
CROSS = (("ckplus", ("tcce",)), ("tcce", ("ckplus",)), ("yale", ("tcce", "ckplus")))
CROSS_WEIGHTS = ((0.2, 0.5), (0.2, 1.0), (0.3, 0.7))  # the range the within-set rows choose


def regression_posteriors(train: FapTable, test: FapTable, evidence: str) -> np.ndarray:
    """(n, 6) P(Theta) of `test`'s rows from a regression learned on `train`: its evidence beyond the
    intercept, as the model reads a direct reading (`DirectReading.log_evidence`), normalised."""
    if evidence == "own":
        reading, shapes = learn_direct_reading(train), None
    else:
        reading, shapes = learn_generic_direct_reading(train, calm_class=False), test.blendshape_columns(BLENDSHAPES)
    return reading_posteriors(reading, test, shapes)[0]


def rows_of(load, name: str, evidence: str) -> FapTable:
    t = load(name, evidence).table
    return t.subset((t.theta_index() >= 0) | t.calm_mask())


def loso(test: str, evidence: str, load, fit) -> dict[str, np.ndarray]:
    """Both readings of every photo of `test`, each person's from what was learned without them."""
    rows = rows_of(load, test, evidence)
    train_mode = "own" if evidence == "own" else "own+generic"  # the own nodes do not depend on the generic ones

    def fit_for(person):
        own, generic = training_tables(load, train_mode, test, SETS, person)
        model = untempered(fit(own, generic))
        return model, concat(own if evidence == "own" else generic)

    return held_out(rows, fit_for, {
        "first": lambda learned, sel: still_posteriors(learned[0], rows.subset(sel), evidence),
        "second": lambda learned, sel: regression_posteriors(learned[1], rows.subset(sel), evidence)})


def cross_rows(evidence: str, load, fit) -> list[str]:
    out = []
    for test, train in CROSS:
        own, generic = training_tables(load, "own" if evidence == "own" else "own+generic", test, train)
        model = untempered(fit(own, generic))
        rows = rows_of(load, test, evidence)
        r = {"first": np.log(np.clip(still_posteriors(model, rows, evidence), 1e-300, 1.0)),
             "second": np.log(np.clip(regression_posteriors(concat(own if evidence == "own" else generic), rows,
                                                            evidence), 1e-300, 1.0))}
        y, expr, every = rows.theta_index(), rows.theta_index() >= 0, np.ones(len(rows), bool)
        top1 = {ab: float(np.mean(combined(r, *ab, every)[expr].argmax(axis=1) == y[expr]))
                for ab in ((1.0, 0.0), (0.0, 1.0), *CROSS_WEIGHTS)}
        out.append(f"  {'+'.join(train)} -> {test} ({expr.sum()} photos): model {top1[1.0, 0.0]:.1%}, regression "
                   f"{top1[0.0, 1.0]:.1%}, product " + ", ".join(f"(a, b) = {ab} {top1[ab]:.1%}" for ab in CROSS_WEIGHTS))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.regression_product", description=__doc__.splitlines()[0])
    ap.add_argument("sets", nargs="*", default=list(SETS))
    ap.add_argument("--neutral", choices=("own", "generic"), default="own")
    ap.add_argument("--cross", action="store_true", help="the cross-set rows too")
    ap.add_argument("--cache", type=Path, default=Path("out/model_cache"))
    args = ap.parse_args(argv)
    from lab.model.build import ITERATIONS
    from lab.model.data import DataError
    from lab.model.datasets import cached_loader
    from lab.model.learn import PRIOR_STRENGTH

    load = cached_loader(args.cache, "regression_product")
    if load is None:
        return 2
    fit = recipe(PRIOR_STRENGTH, ITERATIONS)
    grids = {"model": [(a, 0.0) for a in WEIGHTS[1:]], "regression": [(0.0, b) for b in REGRESSION_WEIGHTS[1:]],
             "product": [ab for ab in itertools.product(WEIGHTS, REGRESSION_WEIGHTS) if ab != (0.0, 0.0)]}
    try:
        for test in args.sets:
            r = loso(test, args.neutral, load, fit)
            print(f"{test} LOSO, {args.neutral} neutral:")
            for name, grid in grids.items():
                print(format_row(name, r, grid), flush=True)
        if args.cross:
            print(f"cross-set, {args.neutral} neutral:")
            print("\n".join(cross_rows(args.neutral, load, fit)), flush=True)
    except (DataError, OSError) as exc:
        print(f"regression_product: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
