"""Labelled FAP tables: the analyzer's CSV (+ an optional labels TSV) -> arrays for learning.

CSV columns (the analyzer's): ``source`` (file name, stills) or ``frame``, ``success``, and
``fap_<key>`` per `protocol.facs.MEASURES` key and per `EXTRA_MEASURES` key (empty / nan = not
measured; a CSV without the extra columns reads them as never measured). Labels come
from a column of the CSV (``--label-column``) or from a TSV joined on the file name
(tcce_dev's ``labels.tsv``: ``path``, ``performer``, ``posed_label`` ...). A label is one
of the six expressions, or "neutral"; anything else (or none) leaves the row unlabelled.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from analyzer.outputs import BLENDSHAPE_COLUMNS, EXTRA_COLUMNS
from analyzer.tracker import BLENDSHAPE_NAMES
from protocol.facs import MEASURES
from protocol.model.structure import MEASURE_KEYS
from protocol.vocabulary import EXPRESSIONS

NEUTRAL = "neutral"


class DataError(ValueError):
    """The input table cannot be used (one-line message)."""


def blendshape_columns(scores: np.ndarray, names) -> np.ndarray:
    """(n, len(names)) the named columns of (n, 52) scores in `BLENDSHAPE_NAMES` order."""
    return np.asarray(scores)[:, [BLENDSHAPE_NAMES.index(n) for n in names]]


@dataclass
class FapTable:
    values: np.ndarray  # (n, n_fap) FAPU, NaN = not measured
    labels: list[str | None]  # expression, "neutral", or None
    performers: list[str | None]
    sources: list[str]
    # (n, 6) a soft label per row (e.g. tcce_dev's observer shares), None: the labels' one-hot
    soft: np.ndarray | None = None
    # (n, 52) the landmarker's blendshape scores (`BLENDSHAPE_NAMES` order, NaN: not given), None: none in the CSV
    blendshapes: np.ndarray | None = None
    # (n, len(EXTRA_KEYS)) the extra measures (`protocol.facs.EXTRA_MEASURES`, FAPU, NaN: not measured), None: none in the CSV
    extras: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.labels)

    def subset(self, mask) -> FapTable:
        """The rows where the boolean `mask` is true, in order."""
        return self.take(np.flatnonzero(np.asarray(mask)))

    def take(self, idx) -> FapTable:
        """The rows at the integer positions `idx`, in that order."""
        idx = np.asarray(idx, dtype=int)
        return FapTable(self.values[idx], [self.labels[i] for i in idx],
                        [self.performers[i] for i in idx], [self.sources[i] for i in idx],
                        None if self.soft is None else self.soft[idx],
                        None if self.blendshapes is None else self.blendshapes[idx],
                        None if self.extras is None else self.extras[idx])

    def blendshape_columns(self, names) -> np.ndarray:
        """(n, len(names)) the scores of the named blendshapes (all NaN without any in the table)."""
        if self.blendshapes is None:
            return np.full((len(self), len(names)), np.nan)
        return blendshape_columns(self.blendshapes, names)

    def extra_columns(self) -> np.ndarray:
        """(n, len(EXTRA_KEYS)) the extra measures (all NaN without any in the table)."""
        return np.full((len(self), len(EXTRA_COLUMNS)), np.nan) if self.extras is None else self.extras

    def calm_mask(self) -> np.ndarray:
        """(n,) bool: the calm photos (label neutral)."""
        return np.array([lb == NEUTRAL for lb in self.labels], dtype=bool)

    def theta_index(self) -> np.ndarray:
        """(n,) expression index, -1 for neutral / unlabelled."""
        return np.array([EXPRESSIONS.index(lb) if lb in EXPRESSIONS else -1 for lb in self.labels], dtype=np.int64)


def _float(text: str | None) -> float:
    if text is None or text.strip() == "":
        return math.nan
    try:
        v = float(text)
    except ValueError:
        return math.nan
    return v if math.isfinite(v) else math.nan


def _truthy(text: str | None) -> bool:
    return (text or "").strip().lower() in ("1", "true", "yes", "y", "t")


def _normalise_label(text: str | None) -> str | None:
    lb = (text or "").strip().lower()
    aliases = {"happy": "happiness", "sad": "sadness", "angry": "anger", "disgusted": "disgust",
               "fearful": "fear", "surprised": "surprise", "calm": NEUTRAL}
    lb = aliases.get(lb, lb)
    return lb if lb in EXPRESSIONS or lb == NEUTRAL else None


def read_labels_tsv(path: str | Path, label_column: str = "posed_label") -> dict[str, tuple[str | None, str | None]]:
    """file name -> (label, performer) from a labels TSV with a ``path`` column."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f, delimiter="\t"))
    except OSError as exc:
        raise DataError(f"cannot read labels {path}: {exc.strerror}") from None
    if not rows or "path" not in rows[0] or label_column not in rows[0]:
        raise DataError(f"{path}: needs columns 'path' and '{label_column}'")
    return {PurePosixPath(r["path"]).name: (_normalise_label(r[label_column]), r.get("performer"))
            for r in rows}


def read_fap_csv(paths: list[str | Path], label_column: str | None = None,
                 labels: dict[str, tuple[str | None, str | None]] | None = None) -> FapTable:
    values, lbs, perf, srcs, shapes, extras = [], [], [], [], [], []
    for path in paths:
        try:
            with open(path, newline="", encoding="utf-8") as f:
                rows = list(csv.DictReader(f))
        except OSError as exc:
            raise DataError(f"cannot read {path}: {exc.strerror}") from None
        if not rows:
            continue
        header = rows[0].keys()
        if not any(m.column in header for m in MEASURES.values()):
            raise DataError(f"{path}: no fap_* columns (expected e.g. {MEASURES['3'].column})")
        if label_column and label_column not in header:
            raise DataError(f"{path}: no label column '{label_column}'")
        for r in rows:
            if "success" in r and not _truthy(r["success"]):
                continue
            source = r.get("source") or r.get("frame") or ""
            label, performer = None, r.get("performer")
            if label_column:
                label = _normalise_label(r[label_column])
            elif labels is not None:
                label, performer = labels.get(PurePosixPath(source).name, (None, performer))
            values.append([_float(r.get(MEASURES[k].column)) for k in MEASURE_KEYS])
            shapes.append([_float(r.get(c)) for c in BLENDSHAPE_COLUMNS])
            extras.append([_float(r.get(c)) for c in EXTRA_COLUMNS])
            lbs.append(label)
            perf.append(performer)
            srcs.append(source)
    if not values:
        raise DataError("no usable rows (every row failed or the files are empty)")
    shapes, extras = np.array(shapes, dtype=np.float64), np.array(extras, dtype=np.float64)
    return FapTable(np.array(values, dtype=np.float64), lbs, perf, srcs,
                    blendshapes=None if np.isnan(shapes).all() else shapes,
                    extras=None if np.isnan(extras).all() else extras)
