"""The held-out accuracy rows of `lab.model.heldout` (what `python -m lab.model.evaluate --all`
prints), computed through that module and kept on disk, one file per row.

The rows take many minutes (an EM fit per held-out person: 61 for CK+), so each row's scores are
stored under a key of everything they depend on: the analyzer's CSV of every photo set in both
neutral modes (their file names carry the photos' bytes and the analyzer's code, see
`lab.model.datasets.analysed_csv`), the sources of `lab/model/` and `protocol/model/` (the
recipe, inference, the expert prior), and the recipe's strength and EM iterations.  A change to
any of them recomputes; a killed run keeps the rows it finished.  Beside each shipped row (own
neutral, and generic neutral read by the generic nodes and the own-neutral estimate), the issue's logistic regression on the
same row (`lab.model.baseline.regression_row`).
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from lab.model.datasets import MODES, PHOTO_SETS, analysed_csv, load_set
from lab.model.heldout import EVALUATION_ONLY, SETS, Scores, plan, recipe, row_name, run_plan
from protocol.asset_dir import PROJECT_ROOT

log = logging.getLogger(__name__)

# the analyzer CSVs are shared with `python -m lab.model.evaluate --all` (its --cache default)
MODEL_CACHE = PROJECT_ROOT / "out" / "model_cache"
REGENERATE = "python -m lab.model.evaluate --all"  # prints the same rows, their confusion matrices as text


@dataclass
class Row:
    kind: str  # "loso" or "cross"
    test_mode: str
    train_mode: str
    test: str
    train: tuple[str, ...]
    scores: Scores
    regression: float  # the logistic regression's top-1 on the same row; NaN where not defined

    @property
    def in_dataset(self) -> bool:
        return self.kind == "loso"


def _sources_digest() -> str:
    h = hashlib.sha256()
    for pkg in ("lab/model", "protocol/model"):
        for p in sorted((PROJECT_ROOT / pkg).glob("*.py")):
            h.update(str(p.relative_to(PROJECT_ROOT)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def rows_key(root: Path, cache: Path = MODEL_CACHE) -> str:
    """The key of the stored rows (runs the analyzer on a set whose CSV is not cached yet)."""
    from lab.model.build import ITERATIONS
    from lab.model.learn import PRIOR_STRENGTH

    h = hashlib.sha256()
    for name in SETS + EVALUATION_ONLY:
        photo_set = PHOTO_SETS[name](root)
        for mode in (MODES if name in SETS else ("generic",)):
            h.update(analysed_csv(photo_set, mode, cache).name.encode())
    h.update(_sources_digest().encode())
    h.update(f"{PRIOR_STRENGTH!r} {ITERATIONS!r}".encode())
    return h.hexdigest()[:12]


def _row_file(folder: Path, row) -> Path:
    return folder / (hashlib.sha256(row_name(*row).encode()).hexdigest()[:12] + ".npz")


def _save(path: Path, s: Scores, regression: float) -> None:
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, name=np.array(s.name), y=s.y, p=s.p, calm=s.calm, notes=np.array(s.notes, dtype=str),
             regression=np.array(regression))
    tmp.replace(path)  # a killed run leaves no half-written row


def _load(path: Path) -> tuple[Scores, float]:
    with np.load(path) as z:
        return Scores(str(z["name"]), z["y"], z["p"], z["calm"], [str(n) for n in z["notes"]]), float(z["regression"])


def _regression(row, load) -> float:
    from lab.model.baseline import regression_row

    acc = regression_row(row, lambda name, mode: load(name, mode).table)
    return float("nan") if acc is None else acc


def held_out_rows(root: Path, store: Path, cache: Path = MODEL_CACHE) -> tuple[list[Row], Path]:
    """Every row of `lab.model.heldout.plan`, from `store/heldout-<key>/` or computed there."""
    from lab.model.build import ITERATIONS
    from lab.model.learn import PRIOR_STRENGTH

    folder = store / f"heldout-{rows_key(root, cache)}"
    folder.mkdir(parents=True, exist_ok=True)
    load = lru_cache(maxsize=None)(lambda name, mode: load_set(name, mode, cache, root))
    fit = recipe(PRIOR_STRENGTH, ITERATIONS)
    rows = []
    for row in plan():
        path = _row_file(folder, row)
        if not path.is_file():
            log.info("computing held-out row: %s", row_name(*row))
            (scores,) = run_plan([row], load, fit)
            _save(path, scores, _regression(row, load))
        scores, regression = _load(path)
        rows.append(Row(*row, scores=scores, regression=regression))
    for stale in store.glob("heldout-*"):  # rows of older code or data
        if stale != folder and stale.is_dir():
            for f in stale.iterdir():
                f.unlink(missing_ok=True)
            stale.rmdir()
    return rows, folder
