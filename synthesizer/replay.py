"""Render a recording (`protocol.recording`) to an MP4, frame for frame as a live session would.

The recording is read in chunks (constant memory) and every frame goes through the same
`render_worker.draw_frame` as a live session's.  A recording cut inside a frame renders every
whole frame and reports the cut; bytes that break the format mid-file stop the replay there
(everything before them is rendered and the video is closed properly) and are reported.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from protocol.decoder import FrameReceived, HeaderReceived, StreamEnded
from protocol.errors import RemoteProtocolError
from protocol.recording import iter_recording

from . import defaults
from .pipeline import FaceAnimator, FrameRenderer
from .render_worker import draw_frame
from .results import SessionResult, aggregate_stats
from .sinks import close_sinks, open_sinks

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
    result = SessionResult(path.stem, str(path))
    renderer: FrameRenderer | None = None
    sinks: list = []
    truncated, error, header_fps = 0, None, None
    started = None
    try:
        events = _timed(iter_recording(path), result)
        try:
            for event in events:
                if isinstance(event, HeaderReceived):
                    header_fps = event.header.fps
                    renderer = FrameRenderer(width, height, channel_order="bgr", antialias=antialias,
                                             animator=animator, timer=result.timer)
                    sinks = open_sinks(out_mp4, header_fps, (width, height), csv_path=csv_path,
                                       frames_dir=frames_dir, arkit_path=arkit_csv,
                                       synthesizer=renderer.animator.synthesizer)
                    result.mp4 = Path(out_mp4)
                    result.csv = Path(csv_path) if csv_path is not None else None
                    started = time.perf_counter()
                elif isinstance(event, FrameReceived):
                    if realtime and started is not None and header_fps:
                        delay = started + event.index / header_fps - time.perf_counter()
                        if delay > 0:
                            time.sleep(delay)  # --realtime paces the replay at the header's rate
                    draw_frame(renderer, sinks, event.index, event.frame, result)  # type: ignore[arg-type]
                elif isinstance(event, StreamEnded):
                    truncated = event.truncated_bytes
        except FileNotFoundError:
            raise ReplayError(f"{path}: no such recording") from None
        except OSError as exc:
            raise ReplayError(f"{path}: cannot read: {exc.strerror or exc}") from None
        except RemoteProtocolError as exc:
            if renderer is None:
                raise ReplayError(f"{path}: not a ninebyte recording: {exc}") from None
            error = str(exc)
            log.warning("%s: stopped at bad bytes after %d frames: %s", path, result.frames, exc)
        if renderer is None:
            raise ReplayError(f"{path}: no complete session header ({truncated} bytes)")
    finally:
        close_sinks(sinks, str(path))
        if renderer is not None:
            renderer.close()
    if truncated:
        log.warning("%s: %d trailing bytes of an incomplete frame ignored", path, truncated)
    stats = aggregate_stats([result])
    stats.update(truncated_bytes=truncated, error=error, header_fps=header_fps, out=str(out_mp4))
    return stats
