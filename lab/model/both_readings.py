"""Research, not shipped: a still that has a calm photo read both ways, against that photo and the generic face.

    python -m lab.model.both_readings [tcce ckplus ...]

Why: the model reads a still with a calm photo as its displacement from that photo (own FAP
nodes), but observers judge the face they see: a performer whose resting face already looks
happy (tcce_dev performer 01, whose calm photos the observers call happy) smiles by little
against it and is misread.  The generic reading (generic FAP nodes and the own nodes on the
own-neutral estimate, `ExpressionModel.likelihood_many(..., "generic")`) sees the face as it is.
Both readings of the same photo are combined as P proportional to P_own ** a * P_generic ** b,
(a, b) chosen on every *other* person's held-out probabilities by the build's objective (log
P(label) on expression photos, the uniform's score on calm ones; `lab.model.evaluate`), the way
the shipped still weight is.  Leave-one-subject-out over the set's people with a calm photo, the
build's recipe trained own+generic on all three sets (`lab.model.heldout`).  Figures: lab/model/README.md.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np
from scipy.special import log_softmax

from lab.model.data import FapTable
from lab.model.evaluate import mean_log_score
from lab.model.heldout import SETS, recipe, still_posteriors, training_tables, untempered
from protocol.vocabulary import EXPRESSIONS

WEIGHTS = np.round(np.arange(0.0, 1.0001, 0.05), 2)


def aligned(own: FapTable, generic: FapTable) -> tuple[FapTable, FapTable]:
    """The photos both tables hold (expression and calm ones), the generic rows in the own rows' order."""
    where = {Path(s).name: i for i, s in enumerate(generic.sources)}
    own = own.subset(np.array([Path(s).name in where for s in own.sources])
                     & ((own.theta_index() >= 0) | own.calm_mask()))
    return own, generic.take([where[Path(s).name] for s in own.sources])


def held_out(rows: FapTable, fit_for, readers: dict) -> dict[str, np.ndarray]:
    """Per row of `rows` (expression and calm photos): label index (-1 calm), person, and the log
    posterior of each reading (``readers``: name -> read(learned, sel) -> P of the rows `sel`), each
    person's rows read by what ``fit_for(person)`` learned without them."""
    people = np.array(rows.performers)
    out = {name: np.zeros((len(rows), 6)) for name in readers}
    for person in sorted(set(people)):
        learned, sel = fit_for(person), people == person
        for name, read in readers.items():
            out[name][sel] = np.log(np.clip(read(learned, sel), 1e-300, 1.0))
    return {"y": rows.theta_index(), "who": people, **out}


def held_out_readings(test: str, load, fit) -> dict[str, np.ndarray]:
    """Per photo of `test`: both readings' untempered log posteriors ("first": own, "second":
    generic) from a model that never saw the person."""
    own, generic = aligned(load(test, "own").table, load(test, "generic").table)

    def fit_for(person):
        model = fit(*training_tables(load, "own+generic", test, SETS, person))
        return untempered(model)

    return held_out(own, fit_for, {"first": lambda m, sel: still_posteriors(m, own.subset(sel), "own"),
                                   "second": lambda m, sel: still_posteriors(m, generic.subset(sel), "generic")})


def combined(r: dict[str, np.ndarray], a: float, b: float, sel: np.ndarray) -> np.ndarray:
    """log P of the rows `sel`, proportional to P_first ** a * P_second ** b."""
    return log_softmax(a * r["first"][sel] + b * r["second"][sel], axis=1)


def log_score(r: dict[str, np.ndarray], a: float, b: float, sel: np.ndarray) -> float:
    """`lab.model.evaluate.mean_log_score` of the rows `sel` (label -1: a calm photo)."""
    lp, y = combined(r, a, b, sel), r["y"][sel]
    return mean_log_score(y[y >= 0], lp[y >= 0], lp[y < 0])


def held_out_combination(r: dict[str, np.ndarray], grid) -> tuple[np.ndarray, set]:
    """(n, 6) log P with each person's (a, b) fitted on the others, and the weights chosen."""
    out, chosen = np.zeros_like(r["first"]), set()
    for person in sorted(set(r["who"])):
        a, b = max(grid, key=lambda ab: log_score(r, *ab, r["who"] != person))
        out[r["who"] == person] = combined(r, a, b, r["who"] == person)
        chosen.add((float(a), float(b)))
    return out, chosen


def format_row(name: str, r: dict[str, np.ndarray], grid) -> str:
    logp, chosen = held_out_combination(r, grid)
    y, expr = r["y"], r["y"] >= 0
    hit = logp[expr].argmax(axis=1) == y[expr]
    recall = " ".join(f"{e[:4]} {hit[y[expr] == i].mean():.0%}" for i, e in enumerate(EXPRESSIONS) if (y[expr] == i).any())
    calm = np.exp(logp[~expr]).max(axis=1).mean() if (~expr).any() else float("nan")
    weights = ", ".join(f"({a:g}, {b:g})" for a, b in sorted(chosen))
    return f"  {name}: top-1 {hit.mean():.1%} of {expr.sum()}, calm max P {calm:.3f}; recall {recall}; (a, b) {weights}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.both_readings", description=__doc__.splitlines()[0])
    ap.add_argument("sets", nargs="*", default=["tcce", "ckplus"])
    ap.add_argument("--cache", type=Path, default=Path("out/model_cache"))
    args = ap.parse_args(argv)
    from lab.model.build import ITERATIONS
    from lab.model.data import DataError
    from lab.model.datasets import cached_loader
    from lab.model.learn import PRIOR_STRENGTH

    load = cached_loader(args.cache, "both_readings")
    if load is None:
        return 2
    fit = recipe(PRIOR_STRENGTH, ITERATIONS)
    grids = {"own reading (shipped)": [(a, 0.0) for a in WEIGHTS[1:]],
             "generic reading": [(0.0, b) for b in WEIGHTS[1:]],
             "both readings": [ab for ab in itertools.product(WEIGHTS, WEIGHTS) if ab != (0.0, 0.0)]}
    try:
        for test in args.sets:
            r = held_out_readings(test, load, fit)
            print(f"{test} LOSO, people with a calm photo:")
            for name, grid in grids.items():
                print(format_row(name, r, grid), flush=True)
    except (DataError, OSError) as exc:
        print(f"both_readings: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
