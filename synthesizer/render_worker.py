"""A session's renderer off the event loop: its GL context, pipeline and file sinks.

`draw_frame` is the per-frame path every output shares (live sessions and replay).
`RenderWorker` runs one session's `SessionRenderer` in a process of its own (moderngl
holds the GIL while GL works, so render threads of one process do not run in
parallel) or in a thread (cheaper to start, for tests and single sessions).
"""

from __future__ import annotations

import asyncio
import multiprocessing
import signal
import time
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from .pipeline import FaceAnimator, FrameRenderer, StageTimer
from .results import SessionResult
from .sinks import PreviewHub, close_sinks, open_sinks


def output_paths(out_dir: Path, session_id: str) -> tuple[Path, Path]:
    """Where a session's video and FAP CSV go: OUT/<id>.mp4 and OUT/<id>.faps.csv."""
    return out_dir / f"{session_id}.mp4", out_dir / f"{session_id}.faps.csv"


def draw_frame(renderer: FrameRenderer, sinks: list, index: int, frame, result: SessionResult) -> np.ndarray:
    """Render one received frame, then hand it to every sink; returns the (BGR) image."""
    t0 = time.perf_counter()
    if result.first_frame_at is None:
        result.first_frame_at = t0
    rendered = renderer.render_frame(frame)
    t1 = time.perf_counter()
    for sink in sinks:
        sink.write(index, frame, rendered)
    t2 = time.perf_counter()
    result.timer.add("write", t2 - t1)
    result.frames += 1
    result.last_frame_at = t2
    return rendered.image


class SessionRenderer:
    """One session's GL context, pipeline and file sinks, inside its worker (a thread or a process)."""

    def __init__(self, session_id: str, config, fps: float, keep_images: bool, animator: FaceAnimator | None = None):
        self.result = SessionResult(session_id, "")
        self.keep_images = keep_images
        self.sinks: list = []
        self.renderer = FrameRenderer(config.width, config.height, channel_order="bgr", antialias=config.antialias,
                                      animator=animator, timer=self.result.timer)
        mp4, csv = output_paths(config.out_dir, session_id)
        frames_dir = config.frames_dir / session_id if config.frames_dir is not None else None
        try:
            self.sinks = open_sinks(mp4, fps, (config.width, config.height), csv_path=csv, frames_dir=frames_dir,
                                    arkit_path=mp4.with_suffix(".arkit.csv") if config.arkit_csv else None,
                                    vmc=config.vmc, synthesizer=self.renderer.animator.synthesizer)
        except Exception:
            self.close()
            raise

    def render(self, index: int, frame) -> np.ndarray | None:
        image = draw_frame(self.renderer, self.sinks, index, frame, self.result)
        return image if self.keep_images else None  # images cross a process boundary only for the preview

    def close(self) -> dict:
        close_sinks(self.sinks, self.result.session_id)
        self.sinks = []
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None  # type: ignore[assignment]
        r = self.result
        return {"frames": r.frames, "first": r.first_frame_at, "last": r.last_frame_at,
                "total": dict(r.timer.total), "count": dict(r.timer.count)}


# A render process holds one session: these run in it (module level, so they pickle by name).
_PROCESS_SESSION: SessionRenderer | None = None


def _process_open(session_id: str, config, fps: float, keep_images: bool) -> None:
    global _PROCESS_SESSION
    # Ctrl-C reaches the whole process group; the server decides when a session ends and
    # asks this process to close its video properly, so the render process ignores it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _PROCESS_SESSION = SessionRenderer(session_id, config, fps, keep_images)


def _process_render(index: int, frame) -> np.ndarray | None:
    return _PROCESS_SESSION.render(index, frame)  # type: ignore[union-attr]


def _process_close() -> dict:
    global _PROCESS_SESSION
    session, _PROCESS_SESSION = _PROCESS_SESSION, None
    return session.close() if session is not None else {}


def process_context():
    """Render processes start from a fork server that has imported the pipeline once (fast
    starts; never a fork of a process holding GL contexts or threads)."""
    methods = multiprocessing.get_all_start_methods()
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["synthesizer.render_worker"])
        return ctx
    return multiprocessing.get_context("spawn")


WORKER_KINDS = ("process", "thread")


class RenderWorker:
    """A session's renderer in its own process or thread; frames run in order."""

    def __init__(self, result: SessionResult, config, fps: float, animator: FaceAnimator,
                 preview: PreviewHub | None = None):
        self.result, self.config, self.fps, self.animator, self.preview = result, config, fps, animator, preview
        self.kind = config.workers
        if self.kind not in WORKER_KINDS:
            raise ValueError(f"workers must be one of {WORKER_KINDS}, not {self.kind!r}")
        if self.kind == "process":
            self._executor = ProcessPoolExecutor(max_workers=1, mp_context=process_context())
        else:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"render-{result.session_id}")
        self._session: SessionRenderer | None = None  # thread kind only
        result.mp4, result.csv = output_paths(config.out_dir, result.session_id)
        self._opened = False

    def _thread_open(self) -> None:
        self._session = SessionRenderer(self.result.session_id, self.config, self.fps, self.preview is not None,
                                        self.animator)

    def _thread_render(self, index: int, frame):
        return self._session.render(index, frame)  # type: ignore[union-attr]

    def _thread_close(self) -> dict:
        session, self._session = self._session, None
        return session.close() if session is not None else {}

    async def open(self) -> None:
        if self.kind == "process":
            fut = self._executor.submit(_process_open, self.result.session_id, self.config, self.fps,
                                        self.preview is not None)
        else:
            fut = self._executor.submit(self._thread_open)
        await asyncio.wrap_future(fut)
        self._opened = True
        if self.preview is not None:
            self.preview.open(self.result.session_id)

    def submit(self, index: int, frame) -> Future:
        fn = _process_render if self.kind == "process" else self._thread_render
        fut = self._executor.submit(fn, index, frame)
        if self.preview is not None:
            hub, sid = self.preview, self.result.session_id

            def publish(done: Future) -> None:
                if not done.cancelled() and done.exception() is None and done.result() is not None:
                    hub.publish(sid, index, done.result())

            fut.add_done_callback(publish)
        return fut

    async def close(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            if self._opened:
                fn = _process_close if self.kind == "process" else self._thread_close
                self._merge(await asyncio.wrap_future(self._executor.submit(fn)))
        finally:
            if self.preview is not None:
                self.preview.close(self.result.session_id)
            await loop.run_in_executor(None, self._executor.shutdown)  # reap the process

    def _merge(self, stats: dict) -> None:
        r = self.result
        r.frames = stats.get("frames", r.frames)
        r.first_frame_at, r.last_frame_at = stats.get("first"), stats.get("last")
        timer = StageTimer()
        timer.total.update(stats.get("total", {}))
        timer.count.update(stats.get("count", {}))
        r.timer.merge(timer)
