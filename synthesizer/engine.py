"""One GL context serving many sessions: the render path every output shares.

A `RenderEngine` owns one `FrameRenderer` (one GL context, its programs and buffers,
made once) and, per session it serves, that session's sinks and counters.  Frames of
different sessions are drawn one after another in the order they are handed in; each
session's frames therefore reach its sinks in order.  Live sessions (in a render
worker, `worker.py`) and ``replay`` both hand frames in with `RenderEngine.submit`, so a
replay is pixel for pixel what the live session rendered.

One frame is in flight: `submit` poses a frame (its FAPs, the deformed and turned mesh: the
CPU's half) while the rasterizer's threads still draw the frame handed in before it, then
reads that one back and starts drawing the new one; `flush` reads back the last.  So a
worker with frames queued keeps the rasterizer busy while it poses the next (640x480 with
FXAA, one frame after another: 95-103 -> 127-135 fps here), and one with nothing queued
flushes at once, so a lone frame is not held back for the next.

The sinks write (the video encodes) on the engine's writer thread (`writer.SinkWriter`),
in the order the frames were drawn, while the next frame is drawn: H.264 encoding is
about a fifth of a 640x480 frame's CPU time, and the encoder and the rasterizer's waits
let go of the GIL, so on a machine with a free core the two overlap.

A failure that belongs to one session (its sink cannot write, the disk is full, a frame
cannot be posed or read back) ends that session only: what it had drawn before is written,
its outputs are closed at once, its later frames are refused with the same reason, and the
other sessions carry on.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .pipeline import FaceAnimator, FrameRenderer, PosedFrame, RenderedFrame
from .session_outputs import OutputSpec, SessionFailed, SinkError
from .sinks import close_sinks, open_sinks
from .stage_timer import StageTimer
from .writer import SinkWriter

# Called on the writer thread once a frame's sinks have written it: (the frame drawn, None or why not;
# the frame is None where it could not be read back).
Written = Callable[["RenderedFrame | None", "str | None"], None]

log = logging.getLogger(__name__)


@dataclass
class _Served:
    spec: OutputSpec
    sinks: list
    timer: StageTimer = field(default_factory=StageTimer)
    frames: int = 0
    first: float | None = None
    last: float | None = None
    failure: str | None = None

    def stats(self) -> dict:
        return {"frames": self.frames, "first": self.first, "last": self.last, "total": dict(self.timer.total),
                "count": dict(self.timer.count), "failure": self.failure}


@dataclass(frozen=True)
class _InFlight:
    """A frame handed in and drawing, not yet read back."""

    sid: str
    served: _Served
    index: int
    frame: object  # the received `protocol.frame.Frame`
    posed: PosedFrame
    written: Written | None


class RenderEngine:
    """Renders frames of many sessions with one GL context; build and use it in one thread
    (the sinks write on the engine's own writer thread)."""

    def __init__(self, width: int, height: int, antialias: str = "fxaa", animator: FaceAnimator | None = None):
        self.width, self.height = width, height
        self.renderer = FrameRenderer(width, height, channel_order="bgr", antialias=antialias, animator=animator)
        self.sessions: dict[str, _Served] = {}
        self.writer = SinkWriter()
        self._in_flight: _InFlight | None = None  # handed in, drawing, not yet read back

    def warm_up(self) -> None:
        """Draw one neutral frame and drop it, before any session: llvmpipe compiles the shaders at
        the first draw (21 ms for that first 160x120 frame against 3-4 ms for the next, measured
        here), which would otherwise fall on the first session's first frame and on every session
        queued behind it on this worker.  Leaves no trace in any session's timings."""
        self.flush()
        timer, self.renderer.timer = self.renderer.timer, StageTimer()
        try:
            self.renderer.render(np.full(6, 1.0 / 6.0))
        finally:
            self.renderer.timer = timer

    def open(self, sid: str, spec: OutputSpec) -> None:
        """Open the session's outputs; `SessionFailed` (nothing left open) if they cannot be."""
        if sid in self.sessions:
            raise SessionFailed(f"session {sid} is already open")
        try:
            sinks = open_sinks(spec.mp4, spec.fps, (self.width, self.height), csv_path=spec.csv,
                               frames_dir=spec.frames_dir, arkit_path=spec.arkit, vmc=spec.vmc,
                               synthesizer=self.renderer.animator.synthesizer)
        except Exception as exc:
            raise SessionFailed(str(exc)) from None
        self.sessions[sid] = _Served(spec, sinks)

    def render(self, sid: str, index: int, frame, written: Written | None = None) -> RenderedFrame:
        """Draw frame ``index`` of session ``sid`` now and return it (`submit`, then `flush`)."""
        self.submit(sid, index, frame, written)
        rendered = self.flush()
        if rendered is None:
            raise SessionFailed(self.sessions[sid].failure)
        return rendered

    def submit(self, sid: str, index: int, frame, written: Written | None = None) -> None:
        """Hand in frame ``index`` of session ``sid``. It is posed now, while the frame handed in before it
        (of any session) is still being drawn; that one is then read back and handed to its sinks, and
        this one starts drawing (`flush` reads it back: call it when no frame follows at once). The sinks
        write on the writer thread, in the order the frames came, then ``written(rendered, error)`` is
        called there. `SessionFailed` if the session has failed (its outputs, an earlier frame) or this
        frame cannot be posed or drawn."""
        served = self.sessions.get(sid)
        if served is None:
            raise SessionFailed(f"session {sid} is not open")
        if served.failure is not None:
            raise SessionFailed(served.failure)
        if served.first is None:
            served.first = time.perf_counter()
        self.renderer.timer = served.timer
        try:
            posed = self.renderer.pose_frame(frame)
        except Exception as exc:
            self._refuse(sid, served, exc, index)
        self.flush()
        if served.failure is not None:  # its frame in flight could not be read back
            raise SessionFailed(served.failure)
        try:
            self.renderer.draw(posed)  # untimed here: its time is counted with its `finish`
        except Exception as exc:
            self._refuse(sid, served, exc, index)
        self._in_flight = _InFlight(sid, served, index, frame, posed, written)

    def flush(self) -> RenderedFrame | None:
        """Read back the frame in flight and hand it to its sinks; that frame, or None (none in flight,
        or it could not be read back: its session then ends, and ``written`` hears why)."""
        job, self._in_flight = self._in_flight, None
        if job is None:
            return None
        self.renderer.timer = job.served.timer
        try:
            rendered = self.renderer.finish(job.posed)
        except Exception as exc:
            self._end_now(job.sid, job.served, f"{type(exc).__name__}: {exc}", job.index, refused=job)
            return None
        self.writer.put(lambda: self._write(job, rendered))
        return rendered

    def _refuse(self, sid: str, served: _Served, exc: Exception, index: int) -> None:
        """This frame of this session could not be posed or drawn: the session's failure. Its outputs
        close now, the other sessions carry on; raises `SessionFailed`."""
        self.flush()
        self._end_now(sid, served, f"{type(exc).__name__}: {exc}", index)
        raise SessionFailed(served.failure) from None

    def _end_now(self, sid: str, served: _Served, reason: str, index: int,
                 refused: _InFlight | None = None) -> None:
        """End a session at frame ``index``, at once: the frames drawn before it are written, ``refused``'s
        ``written`` hears why, the session's outputs close, and its later frames are refused."""
        self.writer.drain()  # what was drawn before the failure reaches the outputs
        self._fail(sid, served, reason, index)
        if refused is not None:
            self.writer.put(lambda: self._write(refused, None))  # the session has failed: only its answer
            self.writer.drain()
        self._close_sinks(sid, served)

    def _write(self, job: "_InFlight", rendered: RenderedFrame | None) -> None:
        """On the writer thread: the frame into every sink of its session (in order, one frame at a time)."""
        served = job.served
        if served.failure is None:
            t0 = time.perf_counter()
            try:
                for sink in served.sinks:
                    sink.write(job.index, job.frame, rendered)
            except Exception as exc:  # the session's outputs failed (a full disk): close them now
                # a SinkError says it for the user already: "cannot write x.mp4: No space left on device"
                reason = str(exc) if isinstance(exc, SinkError) else f"{type(exc).__name__}: {exc}"
                self._fail(job.sid, served, reason, job.index)
                self._close_sinks(job.sid, served)
            else:
                t1 = time.perf_counter()
                served.timer.add("write", t1 - t0)
                served.frames += 1
                served.last = t1
        if job.written is not None:
            job.written(rendered, served.failure)

    @staticmethod
    def _fail(sid: str, served: _Served, reason: str, index: int) -> None:
        if served.failure is None:
            served.failure = reason
            log.error("%s: frame %d failed: %s", sid, index, reason)

    def close(self, sid: str) -> dict:
        """Close the session's outputs (the video is finished and playable); its stats."""
        self.flush()
        served = self.sessions.pop(sid, None)
        if served is None:
            return {}
        self.writer.drain()  # every frame of the session handed in is written (or refused)
        self._close_sinks(sid, served)
        return served.stats()

    @staticmethod
    def _close_sinks(sid: str, served: _Served) -> None:
        close_sinks(served.sinks, sid)
        served.sinks = []

    def close_all(self) -> None:
        for sid in list(self.sessions):
            self.close(sid)

    def release(self) -> None:
        """Close every session still open, then end the writer and free the GL context."""
        try:
            self.flush()
            self.close_all()
        finally:
            self.writer.close()
            self.renderer.close()
