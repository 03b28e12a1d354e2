"""Render a recording (`protocol.recording`) to an MP4, frame for frame as a live session would.

The recording is read in chunks (constant memory) and every frame goes through the same
`engine.RenderEngine.submit` as a live session's in its render worker, so the replay is
pixel for pixel the live video.  A recording cut inside a frame renders every
whole frame and reports the cut; bytes that break the format mid-file stop the replay there
(everything before them is rendered and the video is closed properly) and are reported.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

from protocol.decoder import FrameReceived, HeaderReceived, StreamEnded
from protocol.errors import RemoteProtocolError
from protocol.recording import iter_recording

from . import defaults
from .engine import RenderEngine
from .pipeline import FaceAnimator
from .results import SessionResult, aggregate_stats, merge_stats
from .session_outputs import OutputSpec, SessionFailed, SinkError

log = logging.getLogger(__name__)


class ReplayError(RuntimeError):
    """The recording could not be replayed at all (no header, unreadable)."""


def _timed(events, result: SessionResult):
    """Pass the events through, timing the decoding of each frame (the "decode" stage)."""
    while True:
        t0 = time.perf_counter()
        try:
            event = next(events)
        except StopIteration:
            return
        if isinstance(event, FrameReceived):
            result.timer.add("decode", time.perf_counter() - t0)
        yield event


def render_recording(path: Path | str, out_mp4: Path | str, *, width: int = defaults.WIDTH,
                     height: int = defaults.HEIGHT, realtime: bool = False, frames_dir: Path | str | None = None,
                     csv_path: Path | str | None = None, antialias: str = defaults.ANTIALIAS,
                     animator: FaceAnimator | None = None, arkit_csv: Path | str | None = None) -> dict:
    """Render ``path`` to ``out_mp4``; returns stats (``frames``, ``fps``, ``stage_ms``, plus
    ``truncated_bytes``, ``error`` and ``header_fps``)."""
    path = Path(path)
    replay = _Replay(path, OutputSpec(Path(out_mp4), 0.0, Path(csv_path) if csv_path is not None else None,
                                      Path(frames_dir) if frames_dir is not None else None,
                                      arkit=Path(arkit_csv) if arkit_csv is not None else None), realtime)
    try:
        replay.run(width, height, antialias, animator)
    except FileNotFoundError:
        raise ReplayError(f"{path}: no such recording") from None
    except OSError as exc:
        raise ReplayError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if replay.truncated:
        log.warning("%s: %d trailing bytes of an incomplete frame ignored", path, replay.truncated)
    stats = aggregate_stats([replay.result])
    stats.update(truncated_bytes=replay.truncated, error=replay.error, header_fps=replay.header_fps,
                 out=str(out_mp4))
    return stats


class _Replay:
    """One recording's events through a `RenderEngine` (made at the header)."""

    def __init__(self, path: Path, spec: OutputSpec, realtime: bool):
        self.path, self.spec, self.realtime = path, spec, realtime
        self.result = SessionResult(path.stem, str(path), mp4=spec.mp4, csv=spec.csv)
        self.engine: RenderEngine | None = None
        self.truncated, self.error, self.header_fps = 0, None, None
        self._started = 0.0

    def run(self, width: int, height: int, antialias: str, animator: FaceAnimator | None) -> None:
        try:
            for event in _timed(iter_recording(self.path), self.result):
                if isinstance(event, HeaderReceived):
                    self._open(event.header.fps, width, height, antialias, animator)
                elif isinstance(event, FrameReceived):
                    self._frame(event)
                elif isinstance(event, StreamEnded):
                    self.truncated = event.truncated_bytes
        except RemoteProtocolError as exc:
            if self.engine is None:
                raise ReplayError(f"{self.path}: not a ninebyte recording: {exc}") from None
            self.error = f"stopped at bad bytes: {exc}"  # exc names the recording and the offset
        except SessionFailed as exc:  # an output failed mid-way (e.g. the disk is full)
            self.error = f"writing the outputs failed: {exc}"
        finally:
            if self.engine is not None:
                self._close()
        if self.engine is None:
            raise ReplayError(f"{self.path}: no complete session header ({self.truncated} bytes)")

    def _close(self) -> None:
        """Finish the outputs (the last frames are written then); a write that failed is the replay's error."""
        try:
            stats = self.engine.close(self.path.stem)
        finally:
            self.engine.release()
        merge_stats(self.result, stats)
        if stats.get("failure") and self.error is None:
            self.error = f"writing the outputs failed: {stats['failure']}"

    def _open(self, fps: float, width: int, height: int, antialias: str, animator) -> None:
        self.header_fps = fps
        self.engine = RenderEngine(width, height, antialias, animator)
        try:
            self.engine.open(self.path.stem, dataclasses.replace(self.spec, fps=fps))
        except SessionFailed as exc:
            raise SinkError(str(exc)) from None  # an output, not the recording: one line from the CLI
        self._started = time.perf_counter()

    def _frame(self, event: FrameReceived) -> None:
        if self.realtime and self.header_fps:
            delay = self._started + event.index / self.header_fps - time.perf_counter()
            if delay > 0:
                time.sleep(delay)  # --realtime paces the replay at the header's rate
        if self.realtime:
            self.engine.render(self.path.stem, event.index, event.frame)  # each frame shown at its time
        else:
            self.engine.submit(self.path.stem, event.index, event.frame)  # read back when the next is posed
