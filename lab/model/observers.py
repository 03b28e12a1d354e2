"""How often tcce_dev's observers agree with their own majority label: the human reference for its rows.

    python -m lab.model.observers [--cache out/model_cache]

tcce_dev's target label is the majority of ~100 observers (`observer_max_label`), and each photo
carries every expression's share of them.  The share that named the majority label is what one
observer drawn at random scores against that label, photo by photo; its mean over the rows the
held-out figures use (`lab.model.heldout`: the expression photos that have a face, and in the own
reading a calm photo of the same performer) is how far a single person would get on the same
scoring - a reference for the model's top-1, not a ceiling (a model may beat one observer).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lab.model.data import FapTable
from protocol.vocabulary import EXPRESSIONS


def majority_share(table: FapTable) -> tuple[np.ndarray, np.ndarray]:
    """(label index, share of observers naming it) of the expression rows whose shares are known."""
    y = table.theta_index()
    if table.soft is None:
        return y[:0], np.zeros(0)
    keep = (y >= 0) & (table.soft.sum(axis=1) > 0)
    soft = table.soft[keep] / table.soft[keep].sum(axis=1, keepdims=True)
    return y[keep], soft[np.arange(keep.sum()), y[keep]]


def format_agreement(name: str, table: FapTable) -> str:
    y, share = majority_share(table)
    per_class = "  ".join(f"{e} {share[y == i].mean():.1%} ({int((y == i).sum())})"
                          for i, e in enumerate(EXPRESSIONS) if (y == i).any())
    return f"{name}: {share.mean():.1%} of {len(y)} photos | {per_class}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.observers", description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path("out/model_cache"), help="the analyzer CSVs lab.model.build keeps")
    args = ap.parse_args(argv)
    from lab.model.data import DataError
    from lab.model.datasets import load_set
    from lab.shared_data import shared_data_root

    root = shared_data_root()
    if root is None:
        print("observers: ../shared/data is absent (tcce_dev lives there)", file=sys.stderr)
        return 2
    try:
        for mode in ("own", "generic"):
            print(format_agreement(f"tcce ({mode} neutral rows)", load_set("tcce", mode, args.cache, root).table))
    except (DataError, OSError) as exc:
        print(f"observers: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
