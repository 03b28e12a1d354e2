"""Screening: should each photo set weigh by its photos, or each set as one?

    python -m lab.model.set_weight_screening [--cache out/model_cache]

tcce_dev has 547 expression photos with a calm one, CK+ 153, yalefaces 44, so a model learned on all
three is mostly tcce_dev's: the regression on the committed FAP columns and extra measures scores
CK+'s people at 91.5% learned on CK+'s other people alone and 84.3% with the other two sets added.
Each set's total weight in the fit is set to (its photos) ** ``power``: 1 every photo alike (what
the build does), 0 every set alike.  The rows: each set's people left out one at a time with the other
sets whole (the model's LOSO rows), and each set left out whole, learned on the other two: the
nearest thing here to the sets the project is measured on and cannot see.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lab.model.baseline import predicted
from lab.model.texture_screening import SETS, columns

POWERS = (1.0, 0.5, 0.0)


def set_weights(sizes: list[int], power: float) -> np.ndarray:
    """One weight per photo: set i's photos weigh sizes[i] ** (power - 1) each (its total sizes[i] ** power),
    scaled to a mean of 1."""
    w = np.concatenate([np.full(n, float(n) ** (power - 1.0)) for n in sizes])
    return w * len(w) / w.sum()


def pooled_loso(sets: dict, target: str, power: float) -> float:
    x, y, people = sets[target]
    others = [sets[n] for n in SETS if n != target]
    hits = np.zeros(len(y), dtype=bool)
    for p in sorted(set(people)):
        held = people == p
        xs, ys = [x[~held]] + [o[0] for o in others], [y[~held]] + [o[1] for o in others]
        hits[held] = predicted(np.vstack(xs), np.concatenate(ys), x[held],
                               sample_weight=set_weights([len(v) for v in ys], power)) == y[held]
    return float(hits.mean())


def left_out_set(sets: dict, target: str, power: float) -> float:
    xs, ys = [sets[n][0] for n in SETS if n != target], [sets[n][1] for n in SETS if n != target]
    x, y, _ = sets[target]
    weights = set_weights([len(v) for v in ys], power)
    return float(np.mean(predicted(np.vstack(xs), np.concatenate(ys), x, sample_weight=weights) == y))


def main(argv: list[str] | None = None) -> int:
    from lab.shared_data import shared_data_or_say

    parser = argparse.ArgumentParser(prog="python -m lab.model.set_weight_screening", description=__doc__.split("\n")[0])
    parser.add_argument("--cache", default="out/model_cache", help="where the analyzer's CSVs of the sets are kept")
    args = parser.parse_args(argv)
    root = shared_data_or_say("set_weight_screening")
    if root is None:
        return 1
    sets = {}
    for name in SETS:
        base, _, y, people = columns(name, root, Path(args.cache), {})
        sets[name] = (base, y, people)
    print("power | " + " | ".join(f"{n} LOSO" for n in SETS) + " | " + " | ".join(f"-> {n}" for n in SETS) + " | mean -> set")
    for power in POWERS:
        within = [pooled_loso(sets, n, power) for n in SETS]
        across = [left_out_set(sets, n, power) for n in SETS]
        print(f"{power:g} | " + " | ".join(f"{v:.3f}" for v in within + across) + f" | {np.mean(across):.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
