"""Research behind the generic stills' calm gate: ``python -m lab.model.calm_gate [tcce ckplus yale]``.

The shipped generic reading (`lab.model.direct_reading.learn_generic_direct_reading`) is one
seven-class regression: its six expressions are the evidence multiplied into the BN's, its seventh
(calm) the probability with which the uniform is mixed in.  This measures it against its parts and
neighbours on the same held-out people (leave-one-subject-out, the build's recipe on every other
person of the three sets, each person's (still weight, exponent) fitted on the others through the
gate, `lab.model.heldout`): the BN's readings alone, ungated and gated; a six-class reading (calm
photos as the uniform target, as the own stills' reading) ungated, and gated by the seven-class
reading's P(calm); and the shipped reading with MediaPipe's "_neutral" score also read by its gate.
Figures: lab/model/README.md ("The generic stills' direct reading").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lab.model.direct_reading import learn_generic_direct_reading
from lab.model.heldout import (SETS, Scores, concat, reading_posteriors, recipe, still_posteriors, tempered_per_person,
                               training_tables, untempered)

NEUTRAL_SCORE = "_neutral"


def _read(reading, test) -> tuple[np.ndarray, np.ndarray | None]:
    return reading_posteriors(reading, test, test.blendshape_columns(reading.blendshapes))


def readings(model, train, test) -> dict[str, tuple]:
    """Per variant: (P_BN, evidence or None, gate or None) of `test`'s rows, untempered."""
    p = still_posteriors(untempered(model), test, "generic")
    shipped = model.generic_direct_reading
    q7, c7 = _read(shipped, test)
    q6, _ = _read(learn_generic_direct_reading(train, calm_class=False), test)
    _, c_neutral = _read(learn_generic_direct_reading(train, blendshapes=shipped.blendshapes + (NEUTRAL_SCORE,)), test)
    return {"the BN's readings alone": (p, None, None),
            "the BN's readings alone, gated": (p, np.full_like(p, 1 / 6), c7),
            "six-class reading, ungated": (p, q6, None),
            "six-class reading, gated by the seven-class P(calm)": (p, q6, c7),
            "seven-class reading (shipped)": (p, q7, c7),
            "seven-class reading, its gate also reading _neutral": (p, q7, c_neutral)}


def loso(test: str, load, fit) -> list[Scores]:
    table = load(test, "generic").table
    people = np.array(table.performers)
    subjects = sorted({s for s in table.performers if s is not None})
    theta, calm = table.theta_index(), table.calm_mask()
    parts: dict[str, list] = {}
    for s in subjects:
        own, generic = training_tables(load, "own+generic", test, SETS, s)
        mine = table.subset(people == s)
        for name, r in readings(fit(own, generic), concat(generic), mine).items():
            parts.setdefault(name, []).append(r)
    e, c = theta >= 0, calm
    who, calm_who = people[e], people[c]
    out = []
    for name, rows in parts.items():
        p = np.concatenate([r[0] for r in rows])
        order = np.concatenate([np.flatnonzero(people == s) for s in subjects])
        ee, cc = e[order], c[order]
        direct = None
        if rows[0][1] is not None:
            q = np.concatenate([r[1] for r in rows])
            g = None if rows[0][2] is None else np.concatenate([r[2] for r in rows])
            direct = (q[ee], q[cc], None if g is None else g[ee], None if g is None else g[cc])
        scores = Scores(name, theta[order][ee], p[ee], p[cc])
        out.append(tempered_per_person(scores, subjects, people[order][ee], people[order][cc], direct))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.calm_gate", description=__doc__.splitlines()[0])
    ap.add_argument("sets", nargs="*", default=["tcce"])
    ap.add_argument("--cache", type=Path, default=Path("out/model_cache"))
    args = ap.parse_args(argv)
    from lab.model.build import ITERATIONS
    from lab.model.data import DataError
    from lab.model.datasets import cached_loader
    from lab.model.learn import PRIOR_STRENGTH

    load = cached_loader(args.cache, "calm_gate")
    if load is None:
        return 2
    try:
        for test in args.sets:
            print(f"{test} LOSO, generic neutral:")
            for s in loso(test, load, recipe(PRIOR_STRENGTH, ITERATIONS)):
                print(f"  {s.name}: top-1 {s.accuracy:.1%} of {len(s.y)}, calm max P {s.calm_max:.3f}", flush=True)
    except (DataError, OSError) as exc:
        print(f"calm_gate: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
