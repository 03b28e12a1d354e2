"""Real clips for the experiments: find them, run the analyzer once per clip, cache its CSV.

The analyzer is run through its own command line (``python -m analyzer SOURCE --csv
FILE --record REC``), exactly as a user would, so the experiments measure the shipped
pipeline.  A CSV is cached under ``<cache>/<clip stem>-<clip hash>-<code hash>.csv``, the
recording of the same run beside it (``.nb``: the wire bytes the synthesizer replays): the
clip's content hash and a hash of the analyzer's and protocol's source files, so editing
either re-runs the analysis and nothing else does.
"""

from __future__ import annotations

import csv
import hashlib
import logging
import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lab.shared_data import shared_data_root
from protocol.asset_dir import ASSET_DIR, PROJECT_ROOT
from analyzer.outputs import EYEBALL_COLUMNS
from protocol.facs import MEASURED_KEYS, MEASURES
from protocol.vocabulary import EXPRESSIONS

log = logging.getLogger(__name__)

DEMO_CLIP = ASSET_DIR / "single_face.mp4"
ANALYZER_TIMEOUT_S = 600
# Every clip is analysed as a layered session: its recording holds each frame's 9 bytes (what a
# 9-byte session sends: the layer never changes them) and the residual layer after them.
CLIP_ARGS = ("--residual",)


class ClipUnavailable(RuntimeError):
    """A clip could not be analysed; the message says why in one line."""


@dataclass(frozen=True)
class AnalysedClip:
    """The analyzer's per-frame output for one clip.

    measures: per frame a dict measure key -> FAPU value (None = that value missing),
        or None for a frame without a face.
    probabilities: (frames, 6) in `EXPRESSIONS` order, as the analyzer sent them (NaN if absent).
    pose_deg: (frames, 3) yaw, pitch, roll in degrees (NaN where unknown).
    recording: the session the same run recorded (one wire frame per CSV row), if any; the
        clips are analysed with the residual layer (`clip_args`), so it is a layered session.
    eyeballs: (frames, 4) the gaze FAPs 23-26 in AU (NaN = not measured), None if the CSV has none.
    """

    name: str
    path: Path
    fps: float
    measures: list[dict[str, float | None] | None]
    probabilities: np.ndarray
    pose_deg: np.ndarray
    recording: Path | None = None
    eyeballs: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return len(self.measures)

    @property
    def success_rate(self) -> float:
        return sum(m is not None for m in self.measures) / max(1, self.n_frames)


def real_clips() -> list[Path]:
    """The demo clip, then the video_dev clips that exist (sorted by name)."""
    clips = [DEMO_CLIP] if DEMO_CLIP.is_file() else []
    root = shared_data_root()
    if root is not None and (root / "video_dev").is_dir():
        clips += sorted(p for p in (root / "video_dev").rglob("*.mp4"))
    return clips


def clip_name(path: Path) -> str:
    return "demo" if path == DEMO_CLIP else path.stem


def _file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:12]


def code_version() -> str:
    """Hash of the analysis code (analyzer/ without evaluation/, protocol/)."""
    h = hashlib.sha256()
    files = sorted(
        p for pkg in ("analyzer", "protocol") for p in (PROJECT_ROOT / pkg).rglob("*")
        if p.is_file() and p.suffix in {".py", ".bif", ".json", ".tsv"} and "evaluation" not in p.parts
        and "__pycache__" not in p.parts
    )
    for p in files:
        h.update(str(p.relative_to(PROJECT_ROOT)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def _cell(value: str) -> float | None:
    value = value.strip()
    if value == "":
        return None
    try:
        v = float(value)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _truthy(value: str) -> bool:
    return value.strip().lower() in {"1", "true", "yes", "ok"}


def read_analyzer_csv(path: Path, name: str, fps: float, clip_path: Path | None = None,
                      recording: Path | None = None) -> AnalysedClip:
    """Parse the analyzer's CSV (frame, timestamp_s, success, ..., fap_<key>..., p_<expression>...)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ClipUnavailable(f"{path.name}: the analyzer wrote no frames")
    columns = rows[0].keys()
    missing = [m.column for k, m in MEASURES.items() if k in MEASURED_KEYS and m.column not in columns]
    if missing:
        raise ClipUnavailable(f"{path.name}: CSV lacks columns {missing[:4]}...")
    measures: list[dict[str, float | None] | None] = []
    probs = np.full((len(rows), len(EXPRESSIONS)), np.nan)
    pose = np.full((len(rows), 3), np.nan)
    eyeballs = np.full((len(rows), len(EYEBALL_COLUMNS)), np.nan) if set(EYEBALL_COLUMNS) <= set(columns) else None
    for t, row in enumerate(rows):
        values = {k: _cell(row[MEASURES[k].column]) for k in MEASURED_KEYS}
        ok = _truthy(row.get("success", "1")) and any(v is not None for v in values.values())
        measures.append(values if ok else None)
        for i, e in enumerate(EXPRESSIONS):
            v = _cell(row.get(f"p_{e}", ""))
            probs[t, i] = np.nan if v is None else v
        for i, c in enumerate(("yaw_deg", "pitch_deg", "roll_deg")):
            v = _cell(row.get(c, ""))
            pose[t, i] = np.nan if v is None else v
        for i, c in enumerate(EYEBALL_COLUMNS if eyeballs is not None else ()):
            v = _cell(row.get(c, ""))
            eyeballs[t, i] = np.nan if v is None else v  # type: ignore[index]
    return AnalysedClip(name, clip_path or path, fps, measures, probs, pose, recording, eyeballs)


def _fps(path: Path) -> float:
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        fps = cap.get(cv2.CAP_PROP_FPS)
    finally:
        cap.release()
    return float(fps) if fps and math.isfinite(fps) and fps > 0 else 30.0


def run_analyzer_to_csv(args: list[str], csv_path: Path, what: str, timeout_s: float,
                        record: Path | None = None) -> None:
    """``python -m analyzer ARGS --csv csv_path [--record record] --quiet``; the outputs appear
    only complete.

    Writes to ``.partial`` files beside them and renames on success (the recording first, so a
    CSV never stands without its recording); failures raise `ClipUnavailable` naming `what`,
    with the analyzer's last stderr line."""
    tmp = csv_path.with_suffix(".partial.csv")
    tmp_rec = None if record is None else record.with_suffix(".partial.nb")
    cmd = [sys.executable, "-m", "analyzer", *args, "--csv", str(tmp), "--quiet"]
    if tmp_rec is not None:
        cmd += ["--record", str(tmp_rec)]
    log.info("analysing %s (%s)", what, " ".join(cmd))
    _run_to(tmp, cmd, what, "the analyzer", "python -m analyzer", timeout_s)
    if tmp_rec is not None:
        tmp_rec.replace(record)
    tmp.replace(csv_path)


def analyse(path: Path, cache_dir: Path, max_frames: int | None = None, version: str | None = None) -> AnalysedClip:
    """The analyzer's output for `path`, from the cache when the clip and the code are unchanged.

    `version`: the code hash to key on (computed once per run by the caller, so one report
    never mixes analyses keyed by different versions while the code is being edited)."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    name = clip_name(path)
    cap = f"-n{max_frames}" if max_frames else ""
    cached = cache_dir / f"{name}-{_file_hash(path)}-{version or code_version()}{cap}.csv"
    recording = cached.with_suffix(".nb")
    if not (cached.is_file() and recording.is_file()):
        args = [str(path), *CLIP_ARGS] + (["--max-frames", str(max_frames)] if max_frames else [])
        run_analyzer_to_csv(args, cached, name, ANALYZER_TIMEOUT_S, record=recording)
        for stale in [*cache_dir.glob(f"{name}-*.csv"), *cache_dir.glob(f"{name}-*.nb")]:  # older code versions
            if stale not in (cached, recording) and stale.name.count("-") == cached.name.count("-"):
                stale.unlink(missing_ok=True)
    return read_analyzer_csv(cached, name, _fps(path), path, recording)


def replay_to_csv(recording: Path, csv_path: Path, what: str, timeout_s: float = ANALYZER_TIMEOUT_S) -> Path:
    """``python -m synthesizer replay REC --csv csv_path``: the FAPs the synthesis end rebuilds
    from the recorded wire bytes, through the shipped command (a tiny unsmoothed video is
    rendered on the way and kept beside the CSV)."""
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = csv_path.with_suffix(".partial.csv")
    cmd = [sys.executable, "-m", "synthesizer", "replay", str(recording), "--out", str(csv_path.with_suffix(".mp4")),
           "--csv", str(tmp), "--size", "96x72", "--antialias", "none"]
    _run_to(tmp, cmd, what, "the replay", "python -m synthesizer replay", timeout_s)
    return tmp.replace(csv_path)


def _run_to(output: Path, cmd: list[str], what: str, doing: str, program: str, timeout_s: float) -> None:
    """Run ``cmd`` from the project root; unless it exits 0 having written ``output``, raise
    `ClipUnavailable` naming `what` (``doing`` took too long, or ``program`` failed with its last
    stderr line)."""
    env = dict(os.environ, PYTHONPATH=str(PROJECT_ROOT))
    try:
        proc = subprocess.run(cmd, cwd=PROJECT_ROOT, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise ClipUnavailable(f"{what}: {doing} took longer than {timeout_s} s") from None
    if proc.returncode != 0 or not output.is_file():
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise ClipUnavailable(f"{what}: `{program}` failed (exit {proc.returncode}): {last}")

