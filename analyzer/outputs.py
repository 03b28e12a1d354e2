"""Where each frame's result goes: the wire sinks, the CSV table, the stage statistics.

All of these are thin: they take a `FrameResult` (or its 9 bytes) and write it.  `Outputs`
holds two kinds of sink, so another output is one more object, not a change to the loop:

* wire sinks get each frame's wire bytes (9, or 9 + k with the residual layer):
  ``submit(frame_bytes, captured)`` and ``close()`` (`analyzer.client.StreamClient`,
  `analyzer.publisher.BrokerPublisher`, `RecordingSink`);
* row sinks get the whole result: ``write(result)`` and ``close()`` (`CsvSink`, `ProgressBar`).

CSV columns (`csv_columns`): ``source`` (stills only: the image's file name), ``frame``
(index in the source; a live source's drops leave gaps), ``timestamp_s`` (media time),
``success`` (1: a face), ``confidence`` (pose-fit quality in (0, 1]: 0.5 ** (RMS control
point misfit / 0.25 cm); 0 without a face), ``yaw_deg, pitch_deg, roll_deg``
(`protocol.pose_convention`), one ``fap_<key>`` per measured key of `protocol.facs.MEASURES`
in FAPU (empty: missing), the eyeball FAPs ``fap_23 .. fap_26`` in AU (`analyzer.residual`;
empty while an eye is closed), one ``fap_<key>`` per `protocol.facs.EXTRA_MEASURES` key in FAPU (the
inner lip's FAPs ``fap_4i, fap_5i, fap_6 .. fap_13`` and more, which only a still's direct reading
reads; against the neutral as measured, without the session's zero points), then ``p_<expression>``
in wire order (empty under --no-model), then ``neutral``: what the FAPs were measured against
(``session``: the calm face learned as the session goes, `analyzer.running_neutral`; ``first-frames``; ``generic``; ``file``;
``labels``/``map`` for stills; empty without a face); with ``--blendshapes``, then the landmarker's
52 blendshape scores ``bs_<name>`` (`analyzer.tracker.BLENDSHAPE_NAMES`, 0..1). Empty cells, never
zeros, for what was not measured.
"""

from __future__ import annotations

import contextlib
import statistics
import time
from collections.abc import Iterable
from pathlib import Path

from analyzer.errors import OutputError
from analyzer.residual import EYEBALL_FAPS
from analyzer.tracker import BLENDSHAPE_NAMES
from protocol.facs import EXTRA_KEYS, EXTRA_MEASURES, MEASURED_KEYS, MEASURES
from protocol.row_files import RowFile
from protocol.vocabulary import EXPRESSIONS

STAGES = ("decode", "track", "pose", "faps", "dbn", "send")
FAP_COLUMNS = tuple(MEASURES[k].column for k in MEASURED_KEYS)
EYEBALL_COLUMNS = tuple(f"fap_{n}" for n in EYEBALL_FAPS)
EXTRA_COLUMNS = tuple(EXTRA_MEASURES[k].column for k in EXTRA_KEYS)
PROBABILITY_COLUMNS = tuple(f"p_{e}" for e in EXPRESSIONS)
BASE_COLUMNS = ("frame", "timestamp_s", "success", "confidence", "yaw_deg", "pitch_deg", "roll_deg")
BLENDSHAPE_COLUMNS = tuple(f"bs_{n}" for n in BLENDSHAPE_NAMES)


def csv_columns(stills: bool = False, blendshapes: bool = False) -> tuple[str, ...]:
    return ((("source",) if stills else ()) + BASE_COLUMNS + FAP_COLUMNS + EYEBALL_COLUMNS + EXTRA_COLUMNS
            + PROBABILITY_COLUMNS
            + ("neutral",) + (BLENDSHAPE_COLUMNS if blendshapes else ()))


def _num(value: float | None, digits: int) -> str:
    return "" if value is None else f"{value:.{digits}f}"


class CsvSink:
    """One row per frame, OpenFace style; empty cells for missing values. Each row reaches the OS as
    it is made, and the file always ends on a whole row (`protocol.row_files`)."""

    def __init__(self, path: str | Path, stills: bool = False, blendshapes: bool = False):
        self.path = Path(path)
        self.stills = stills
        self.blendshapes = blendshapes
        with _naming(self.path, opening=True):
            self._rows = RowFile(self.path, csv_columns(stills, blendshapes))

    def write(self, r) -> None:
        angles = r.pose_angles or (None, None, None)
        row = [r.name] if self.stills else []
        row += [r.index, f"{r.timestamp_s:.4f}", int(r.success), f"{r.confidence:.3f}"]
        row += [_num(a, 3) for a in angles]
        faps = r.faps or {}
        row += [_num(faps.get(k), 2) for k in MEASURED_KEYS]
        eyeballs = r.eyeballs or {}
        row += [_num(eyeballs.get(n), 0) for n in EYEBALL_FAPS]
        extras = r.extras or {}
        row += [_num(extras.get(k), 2) for k in EXTRA_KEYS]
        probs = r.probabilities
        row += [_num(None if probs is None else float(p), 6) for p in (probs if probs is not None else [None] * 6)]
        row.append(r.neutral)
        if self.blendshapes:
            shapes = r.detection.blendshapes if r.detection is not None else None
            row += [""] * len(BLENDSHAPE_NAMES) if shapes is None else [f"{v:.5f}" for v in shapes]
        with _naming(self.path):
            self._rows.write(row)

    def close(self) -> None:
        self._rows.close()


class RecordingSink:
    """A wire sink writing the session to a recording (`protocol.recording`), flushed per frame."""

    def __init__(self, path: str | Path, header, overwrite: bool = True):
        from protocol.recording import RecordingWriter

        self.path = Path(path)
        with _naming(self.path, opening=True):  # the header is written here
            self._writer = RecordingWriter(path, header, overwrite=overwrite)

    def submit(self, frame_bytes: bytes, captured: float | None = None) -> None:
        with _naming(self.path):
            self._writer.write_frame(frame_bytes)

    def close(self) -> None:
        with _naming(self.path):
            self._writer.close()


@contextlib.contextmanager
def _naming(path: Path, opening: bool = False):
    """A failed write says which output and, past its opening, that what came before it is kept (an
    OSError from ``write`` names no file: "[Errno 28] No space left on device" alone).  An existing
    recording under --no-overwrite is not a failed write: it goes on to the CLI's own line (exit 2)."""
    try:
        yield
    except FileExistsError:
        raise
    except OSError as exc:
        kept = "" if opening else " (the frames before are in it)"
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}{kept}") from None


class ProgressBar:
    """A row sink that moves a tqdm bar one frame per result."""

    def __init__(self, total: int | None, label: str):
        from tqdm import tqdm

        self._bar = tqdm(total=total, unit="frame", desc=label, leave=False)

    def write(self, r) -> None:
        self._bar.update(1)

    def close(self) -> None:
        self._bar.close()


class Outputs:
    """Every sink of a run.  `write` hands a result to the wire sinks first (their time is the
    "send" stage and ends the latency), then to the row sinks; `close` closes all of them."""

    def __init__(self) -> None:
        self.wire: list = []
        self.rows: list = []

    def write(self, r) -> float:
        """Hand `r` on; returns time.perf_counter() when its bytes had reached every wire sink."""
        if r.frame_bytes is not None:
            for sink in self.wire:
                sink.submit(r.frame_bytes, r.captured)
        done = time.perf_counter()
        for sink in self.rows:
            sink.write(r)
        return done

    def close(self) -> None:
        """Close every sink (wire first, so the network drains while files close); a failing
        close does not skip the others, and the first failure is raised at the end."""
        failure = None
        for sink in self.wire + self.rows:
            try:
                sink.close()
            except Exception as exc:  # noqa: BLE001 -- re-raised below, after the rest closed
                failure = failure or exc
        self.wire, self.rows = [], []
        if failure is not None:
            raise failure


class StageStats:
    """Per-stage milliseconds, the processing rate (start-up excluded) and the capture drops."""

    def __init__(self) -> None:
        self.ms: dict[str, list[float]] = {s: [] for s in STAGES}
        self.frames = 0
        self.frames_with_face = 0
        self.dropped_capture = 0  # frames the live capture threw away (`FrameResult.dropped_before`)
        self.first_captured: float | None = None
        self.last_done: float | None = None
        self.latencies_ms: list[float] = []  # capture -> frame bytes handed to the wire sinks
        self.intervals_ms: list[float] = []  # between consecutive results: the pace, without the stalls

    def add(self, r, done: float, output_ms: float = 0.0) -> None:
        """Count one result; ``output_ms``: time the outputs took (added to its "send" stage)."""
        self.frames += 1
        self.frames_with_face += int(r.success)
        self.dropped_capture += r.dropped_before
        for stage, value in r.timings.items():
            self.ms[stage].append(value + output_ms if stage == "send" else value)
        if "send" not in r.timings:
            self.ms["send"].append(output_ms)
        if self.first_captured is None or r.captured < self.first_captured:
            self.first_captured = r.captured
        if self.last_done is not None:
            self.intervals_ms.append((done - self.last_done) * 1000.0)
        self.last_done = done
        self.latencies_ms.append((done - r.captured) * 1000.0)

    @property
    def fps(self) -> float:
        # From the first frame leaving the decoder to the last result: loading the model
        # and starting the landmarker happen before capture starts and are not counted.
        if not self.frames or self.last_done is None or self.last_done <= self.first_captured:
            return 0.0
        return self.frames / (self.last_done - self.first_captured)

    def medians(self) -> dict[str, float | None]:
        return {s: (round(statistics.median(v), 3) if v else None) for s, v in self.ms.items()}

    def as_dict(self, extra: dict | None = None) -> dict:
        out = {
            "frames": self.frames,
            "frames_with_face": self.frames_with_face,
            "fps": round(self.fps, 2),
            "stage_ms": self.medians(),
            "latency_ms": round(statistics.median(self.latencies_ms), 3) if self.latencies_ms else None,
            "interval_ms": round(statistics.median(self.intervals_ms), 3) if self.intervals_ms else None,
        }
        out.update(extra or {})
        return out

    def summary_line(self, extra: dict | None = None) -> str:
        med = self.medians()
        stages = " ".join(f"{s}={med[s]:.2f}" if med[s] is not None else f"{s}=-" for s in STAGES)
        line = (f"frames={self.frames} with_face={self.frames_with_face} fps={self.fps:.1f} "
                f"stage_ms(median): {stages}")
        for k, v in (extra or {}).items():
            if not isinstance(v, (dict, list)):
                line += f" {k}={v}"
        return line


def median(values: Iterable[float]) -> float | None:
    values = list(values)
    return statistics.median(values) if values else None
