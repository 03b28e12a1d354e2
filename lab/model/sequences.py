"""Labelled expression sequences (CK+: neutral onset -> apex) as FAP arrays, for the dynamics.

A sequence is a folder of frames, analysed by the shipped analyzer as one video session
(``python -m analyzer FOLDER --csv SEQ.csv --no-model``: the neutral face and the FAPs as a
user's session gets them, except that without the model every frame counts as calm for the
running neutral, `analyzer.running_neutral`; so the CSVs depend on the measuring code alone and
are keyed by `lab.model.datasets.fap_code_version`, not re-made when the model is rebuilt).  ``labels.tsv`` (ckplus_dev/sequences) has one row per frame:
``path``, ``subject``, ``label``, ``sequence``, ``frame_index``, ``n_frames``; every frame carries
the sequence's label, the first frame is the neutral onset and the last one the apex.

`analyse_sequences` runs the analyzer once per sequence into a cache folder (one CSV per
sequence, named ``<sequence>-<hash of its frames>-<code hash>.csv``) and `read_sequences`
reads them back.
"""

from __future__ import annotations

import csv
import hashlib
import logging
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lab.model.data import DataError
from protocol.facs import MEASURES
from protocol.model.structure import MEASURE_KEYS
from protocol.vocabulary import EXPRESSIONS

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Sequence:
    name: str
    subject: str
    label: str  # one of EXPRESSIONS
    values: np.ndarray  # (n, n_fap) FAPU, NaN = not measured (a row of NaN: no face)
    timestamps_s: np.ndarray  # (n,)
    evidence: str = "own"  # what the FAPs were measured against: the session's calm face, or "generic"
    blendshapes: np.ndarray | None = None  # (n, 52) scores in BLENDSHAPE_NAMES order (generic sequences)

    @property
    def theta(self) -> int:
        return EXPRESSIONS.index(self.label)


@dataclass(frozen=True)
class SequenceSpec:
    name: str
    subject: str
    label: str
    folder: Path
    frames: tuple[Path, ...]


def read_sequence_labels(labels_tsv: Path | str) -> list[SequenceSpec]:
    """The sequences a labels TSV lists, frames in frame_index order; labels that are not one
    of the six expressions (e.g. contempt) are skipped."""
    labels_tsv = Path(labels_tsv)
    try:
        with open(labels_tsv, newline="") as f:
            rows = list(csv.DictReader(f, delimiter="\t"))
    except OSError as exc:
        raise DataError(f"{labels_tsv}: cannot read ({exc.strerror or exc})") from None
    need = {"path", "subject", "label", "sequence", "frame_index"}
    if not rows or need - set(rows[0]):
        raise DataError(f"{labels_tsv}: needs the columns {', '.join(sorted(need))}")
    by_seq: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_seq[r["sequence"]].append(r)
    out = []
    for name, rs in sorted(by_seq.items()):
        label = rs[0]["label"].strip().lower()
        if label not in EXPRESSIONS:
            continue
        rs.sort(key=lambda r: int(r["frame_index"]))
        frames = tuple(labels_tsv.parent / r["path"] for r in rs)
        out.append(SequenceSpec(name, rs[0]["subject"], label, frames[0].parent, frames))
    return out


def _frames_hash(spec: SequenceSpec) -> str:
    h = hashlib.sha256()
    for p in spec.frames:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


# How the analyzer measures a sequence, by the neutral it is measured against: "session" is
# what a user's video gets by default; "generic" (no calm face assumed) also writes the
# blendshape scores the generic reading needs (`ExpressionModel.likelihood_many`).
NEUTRAL_ARGS = {"session": (), "generic": ("--neutral", "generic", "--blendshapes")}


def analyse_sequences(labels_tsv: Path | str, cache_dir: Path, version: str, timeout_s: float = 600,
                      neutral: str = "session") -> list[Path]:
    """One analyzer CSV per sequence in `cache_dir` (reused while frames and code are unchanged);
    generic-neutral sequences in its ``generic`` subfolder."""
    from lab.evaluation.clips import run_analyzer_to_csv  # the one way the lab runs the analyzer

    if neutral != "session":
        cache_dir = cache_dir / neutral
    cache_dir.mkdir(parents=True, exist_ok=True)
    out = []
    for spec in read_sequence_labels(labels_tsv):
        if set(p.parent for p in spec.frames) != {spec.folder}:
            raise DataError(f"{spec.name}: frames in more than one folder")
        path = cache_dir / f"{spec.name}-{_frames_hash(spec)}-{version}.csv"
        if not path.is_file():
            run_analyzer_to_csv([str(spec.folder), "--no-model", *NEUTRAL_ARGS[neutral]], path, spec.name, timeout_s)
            for stale in cache_dir.glob(f"{spec.name}-*.csv"):
                if stale != path:
                    stale.unlink(missing_ok=True)
        out.append(path)
    return out


def _cell(text: str | None) -> float:
    try:
        v = float(text) if text not in (None, "") else np.nan
    except ValueError:
        return np.nan
    return v if np.isfinite(v) else np.nan


def _rows(path: Path) -> list[dict]:
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise DataError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not rows or MEASURES["3"].column not in rows[0] or "timestamp_s" not in rows[0]:
        raise DataError(f"{path}: not an analyzer CSV with frames (timestamp_s, fap_* columns)")
    return rows


def read_session_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(values (n, n_fap) with a NaN row for a frame without a face, timestamps (n,)) of one
    analyzer session CSV, every row kept so the frames stay in step with time."""
    rows = _rows(path)
    values = np.full((len(rows), len(MEASURE_KEYS)), np.nan)
    for i, r in enumerate(rows):
        if r.get("success", "1").strip() in ("1", "true", "True"):
            values[i] = [_cell(r.get(MEASURES[k].column)) for k in MEASURE_KEYS]
    return values, np.array([_cell(r["timestamp_s"]) for r in rows])


def read_session_blendshapes(path: Path) -> np.ndarray:
    """(n, 52) blendshape scores of an analyzer CSV written with ``--blendshapes``, in
    `BLENDSHAPE_NAMES` order (NaN where a frame has none)."""
    from analyzer.tracker import BLENDSHAPE_NAMES

    rows = _rows(path)
    if f"bs_{BLENDSHAPE_NAMES[0]}" not in rows[0]:
        raise DataError(f"{path}: no blendshape columns (analyse with --blendshapes)")
    return np.array([[_cell(r.get(f"bs_{n}")) for n in BLENDSHAPE_NAMES] for r in rows])


def read_sequences(csvs: list[Path], labels_tsv: Path | str, evidence: str = "own") -> list[Sequence]:
    """Sequences from analyzer CSVs named ``<sequence>[-...].csv`` and the labels TSV; measured
    against `evidence` ("generic": with their blendshape scores)."""
    specs = {s.name: s for s in read_sequence_labels(labels_tsv)}
    out = []
    for path in csvs:
        path = Path(path)
        name = next((n for n in specs if path.stem == n or path.stem.startswith(n + "-")), None)
        if name is None:
            raise DataError(f"{path.name}: no sequence of {Path(labels_tsv).name} is named so")
        values, times = read_session_csv(path)
        if len(values) != len(specs[name].frames):
            log.warning("%s: %d rows for %d frames", path.name, len(values), len(specs[name].frames))
        shapes = read_session_blendshapes(path) if evidence == "generic" else None
        out.append(Sequence(name, specs[name].subject, specs[name].label, values, times, evidence, shapes))
    return out
