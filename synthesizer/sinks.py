"""Where rendered frames go: an MP4 file, PNG files, the FAP CSV, the ARKit CSV, the live preview.

Every sink has ``write(index, frame, rendered)`` (the received `protocol.frame.Frame` and
the `pipeline.RenderedFrame` drawn from it) and ``close()`` (idempotent;
closing is what makes an MP4 playable, so sessions close in ``finally``).  Images are
BGR (OpenCV's order; the session renders in that order directly).  Sinks run in the
session's render worker.  The preview is different: `PreviewHub` keeps only the newest
image of each live session for the preview page (it never queues: a slow viewer skips
frames, the video never does).
"""

from __future__ import annotations

import csv
import logging
import threading
from pathlib import Path

import cv2
import numpy as np

from protocol.facs import MEASURES
from protocol.vocabulary import EXPRESSIONS

from .deformation import ANIMATED_FAPS

log = logging.getLogger(__name__)


class SinkError(RuntimeError):
    """An output could not be opened or written."""


class Mp4Sink:
    """MP4 (mp4v) via OpenCV; one video frame per written image."""

    def __init__(self, path: Path | str, fps: float, size: tuple[int, int]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.size = size
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
        if not self._writer.isOpened():
            raise SinkError(f"cannot open {self.path} for writing (OpenCV mp4v)")
        self.frames = 0

    def write(self, index: int, frame, rendered) -> None:
        self._writer.write(rendered.image)
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None


class PngSink:
    """One PNG per frame: DIR/frame_000000.png (the received frame index)."""

    def __init__(self, directory: Path | str, prefix: str = "frame"):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.prefix = prefix

    def write(self, index: int, frame, rendered) -> None:
        path = self.directory / f"{self.prefix}_{index:06d}.png"
        if not cv2.imwrite(str(path), rendered.image):
            raise SinkError(f"cannot write {path}")

    def close(self) -> None:
        pass


FAP_COLUMNS = tuple(f"fap_{n}" for n in ANIMATED_FAPS)
AMPLITUDE_COLUMNS = tuple(f"amp_{k}" for k in MEASURES)
CSV_COLUMNS = ("frame", *(f"p_{e}" for e in EXPRESSIONS), "yaw", "pitch", "roll", *FAP_COLUMNS, *AMPLITUDE_COLUMNS)


class FapCsvSink:
    """DIR/<session>.faps.csv: per frame its index, the six received probabilities, the pose,
    every signed FAP value the face was posed with (FAPU, columns fap_3 ... fap_62; the eyeball
FAPs 23-26 in AU, 0 unless the residual layer sets them) and the Eq. 11
    amplitude of every measure (amp_3, amp_5_, ...), as the pipeline computed them."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(CSV_COLUMNS)
        self.rows = 0

    def write(self, index: int, frame, rendered) -> None:
        faps, amps = rendered.fap_values, rendered.amplitudes
        row = [index, *(f"{p:.6f}" for p in frame.probabilities), f"{frame.yaw:.3f}", f"{frame.pitch:.3f}",
               f"{frame.roll:.3f}", *(f"{faps.get(n, 0.0):.3f}" for n in ANIMATED_FAPS),
               *(f"{amps.get(k, 0.0):.3f}" for k in MEASURES)]
        self._csv.writerow(row)
        self.rows += 1
        self._file.flush()  # to the OS per row: a crash of this process loses no row

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def open_sinks(mp4: Path | str, fps: float, size: tuple[int, int], *, csv_path: Path | str | None = None,
               frames_dir: Path | str | None = None, arkit_path: Path | str | None = None,
               vmc: tuple[str, int] | None = None, synthesizer=None) -> list:
    """The sinks of one rendering (live session or replay): the MP4, and when asked the FAP CSV,
    the PNG frames, the ARKit CSV and a VMC sender to (host, port) (the last two take their
    scales from ``synthesizer``'s expression model).  A folder or file that cannot be made is a
    `SinkError` (an output, not an input, failed); whatever was already opened is closed first."""
    sinks: list = []
    try:
        sinks.append(Mp4Sink(mp4, fps, size))
        if csv_path is not None:
            sinks.append(FapCsvSink(csv_path))
        if frames_dir is not None:
            sinks.append(PngSink(frames_dir))
        if arkit_path is not None or vmc is not None:
            from .arkit import ArkitCsvSink, ArkitMapping
            mapping = ArkitMapping(synthesizer)
            if arkit_path is not None:
                sinks.append(ArkitCsvSink(arkit_path, fps, mapping))
            if vmc is not None:
                from .vmc import VmcSink
                sinks.append(VmcSink(*vmc, mapping))
    except BaseException as exc:
        close_sinks(sinks)
        if isinstance(exc, OSError):
            raise SinkError(f"cannot create {exc.filename or mp4}: {exc.strerror or exc}") from None
        raise
    return sinks


def close_sinks(sinks: list, owner: str = "") -> None:
    """Close every sink, even when one fails (logged, naming ``owner``): each video must still be finished."""
    for sink in sinks:
        try:
            sink.close()
        except Exception:
            log.exception("%s: closing %s failed", owner, type(sink).__name__)


class PreviewHub:
    """Newest frame per live session, shared between render threads and the preview server."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._frames: dict[str, tuple[int, np.ndarray | None]] = {}
        self._listeners: list = []  # callables(session_id) run on every publish (thread-safe wakeups)

    def open(self, session_id: str) -> None:
        with self._lock:
            self._frames[session_id] = (-1, None)

    def close(self, session_id: str) -> None:
        with self._lock:
            self._frames.pop(session_id, None)
        self._notify(session_id)

    def publish(self, session_id: str, index: int, image: np.ndarray) -> None:
        with self._lock:
            if session_id not in self._frames:
                return
            self._frames[session_id] = (index, image)
        self._notify(session_id)

    def sessions(self) -> list[str]:
        with self._lock:
            return sorted(self._frames)

    def newest(self, session_id: str) -> tuple[int, np.ndarray | None] | None:
        """(frame index, BGR image) of the newest frame, (-1, None) before the first, None if gone."""
        with self._lock:
            return self._frames.get(session_id)

    def add_listener(self, callback) -> None:
        self._listeners.append(callback)

    def remove_listener(self, callback) -> None:
        if callback in self._listeners:
            self._listeners.remove(callback)

    def _notify(self, session_id: str) -> None:
        for cb in list(self._listeners):
            try:
                cb(session_id)
            except Exception:  # a dead listener must not break rendering
                log.exception("preview listener failed")
