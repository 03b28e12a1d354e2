"""One live session's side of its render worker: open, frames in order, close, and the preview.

The first frame that fails (the session's outputs, or its worker died) sets ``failed``,
which the session's read loop waits on next to the socket: a session whose worker died
ends at once, not when it next has a frame to hand over.

A session that ends before its first frame (its peer gave up during the handshake, or
never sent one) leaves no files: the outputs opened for it are removed when they close.
Nothing is lost by that: such an MP4 holds no frame to play and such a CSV no row, and the
session itself is still logged and counted (its result, 0 frames, no mp4).  Once a frame
was handed to the worker the files stay, whatever the worker confirmed before it ended.
An open that the worker answers too late is closed (and removed) once it is done.
"""

from __future__ import annotations

import asyncio
import logging
import time

from protocol.reply import ANSWER_WITHIN_S

from .session_outputs import OutputSpec
from .render_pool import WorkerDied, WorkerHandle
from .results import SessionResult, merge_stats
from .preview_hub import PreviewHub

log = logging.getLogger(__name__)

# s: a worker that takes longer to open a session's outputs is not answering; opening is the one
# step between reading a header and answering it that can take a while, so it gets the whole deadline
OPEN_TIMEOUT = ANSWER_WITHIN_S


class SessionRendering:
    def __init__(self, worker: WorkerHandle, sid: str, spec: OutputSpec, preview: PreviewHub | None = None):
        self.worker, self.sid, self.spec, self.preview = worker, sid, spec, preview
        self._open = False
        self.failed = asyncio.Event()
        self.failure: BaseException | None = None
        self.written = 0  # frames the worker confirmed (what the video holds if its stats are lost)
        self.max_gap = 0.0  # s: the longest wait between two confirmed frames (a stall others caused)
        self._asked: float | None = None  # when the worker was asked to open the outputs
        self.start: float | None = None  # s: from then to the first frame written (what a new caller waits for)
        self._first: float | None = None
        self._last: float | None = None

    async def open(self) -> None:
        """Open the outputs on the worker; `session_outputs.SessionFailed` / `WorkerDied` if they cannot be."""
        self._asked = time.perf_counter()
        try:
            await asyncio.wait_for(self.worker.open(self.sid, self.spec), OPEN_TIMEOUT)
        except (TimeoutError, asyncio.TimeoutError):
            self._close_late_open()
            raise WorkerDied(f"render worker {self.worker.pid or self.worker.number} did not answer "
                             f"in {OPEN_TIMEOUT:g} s") from None
        self._open = True
        lost = self.worker.lost(self.sid)
        if lost is not None:
            lost.add_done_callback(self._lost)
        if self.preview is not None:
            self.preview.open(self.sid)

    def submit(self, index: int, frame) -> asyncio.Future:
        if self._first is None:
            self._first = time.perf_counter()
        fut = self.worker.submit(self.sid, index, frame)
        fut.add_done_callback(lambda done: self._settled(index, done))
        return fut

    def _lost(self, lost: asyncio.Future) -> None:
        if not lost.cancelled() and lost.exception() is not None and self.failure is None:
            self.failure = lost.exception()
            self.failed.set()

    def _settled(self, index: int, done: asyncio.Future) -> None:
        if done.cancelled():
            return
        if done.exception() is not None:
            if self.failure is None:
                self.failure = done.exception()
                self.failed.set()
            return
        self.written += 1
        now = time.perf_counter()
        if self._last is not None:
            self.max_gap = max(self.max_gap, now - self._last)
        elif self._asked is not None:
            self.start = now - self._asked
        self._last = now
        if self.preview is not None and done.result() is not None:
            self.preview.publish(self.sid, index, done.result())

    async def close(self, result: SessionResult) -> None:
        """Close the outputs (the video finished) and fold the worker's counts into ``result``."""
        try:
            if self._open:
                stats = await self.worker.close(self.sid)
                if not stats:  # the worker is gone with its counts: what it confirmed
                    stats = {"frames": self.written, "first": self._first, "last": self._last}
                merge_stats(result, stats)
                result.max_gap_ms = 1000.0 * self.max_gap
                result.start_ms = None if self.start is None else 1000.0 * self.start
                if self._first is None and not result.frames:  # no frame ever reached the worker
                    self._remove_outputs()
                    result.mp4 = result.csv = None
        finally:
            self._open = False
            if self.preview is not None:
                self.preview.close(self.sid)

    def _close_late_open(self) -> None:
        """The worker will open the outputs after all (its requests are answered in order): close
        them right after, and remove what that left."""
        def closed(done: asyncio.Future) -> None:
            if not done.cancelled() and done.exception() is None:
                self._remove_outputs()

        self.worker.close(self.sid).add_done_callback(closed)

    def _remove_outputs(self) -> None:
        """No frame was rendered: no video, CSV or folder of PNGs is left for the session."""
        for path in (self.spec.mp4, self.spec.csv, self.spec.arkit):
            if path is not None:
                path.unlink(missing_ok=True)
        if self.spec.frames_dir is not None:
            try:
                self.spec.frames_dir.rmdir()
            except OSError:  # absent, or not empty (then it holds something worth keeping)
                pass
        log.info("%s: no frame arrived; its outputs were removed", self.sid)
