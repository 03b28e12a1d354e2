"""The server's render workers: a fixed pool, started with the server, serving every session.

Each worker (`worker.serve`) holds one GL context and renders the frames of the
sessions assigned to it (the least loaded worker gets a new session), each session's
in the order they were handed in, the sessions in turn (`fair_queue`).  A worker is a
process (the default: one per core, since moderngl holds the GIL while GL works) or,
for tests and small machines, a thread of the server.  The event loop never blocks on a worker: messages go out through a queue
drained by a sender thread and come back through a reader thread that hands them to
the loop.  Every request is an `asyncio.Future` that the answer resolves.

A worker that dies (killed, a crash inside GL) fails every request of its sessions
with `WorkerDied` — those sessions end with that reason, their videos playable up to
the frames written — and the pool starts a replacement; the server serves on.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
import queue
import signal
import threading
from collections import deque
from dataclasses import dataclass, field

from .session_outputs import OutputSpec, SessionFailed

log = logging.getLogger(__name__)

WORKER_KINDS = ("process", "thread")
START_TIMEOUT = 120.0  # s for a worker to import, build the face and make its GL context
STOP_TIMEOUT = 10.0  # s for a worker to close its sessions' videos and end, once told to stop


class WorkerDied(RuntimeError):
    """The render worker serving this session died."""


WORKER_MODULE = "synthesizer.render_preload"  # what the fork server imports before it forks a worker


def _worker_process(conn, engine_args: tuple) -> None:
    """A render worker process's entry point.  The renderer is imported here, in the worker: the
    server itself never draws, so it never loads the face, the mesh tools or GL (~65 MB, ~1 s)."""
    from .worker import process_main
    process_main(conn, engine_args)


def default_worker_count(kind: str) -> int:
    """One render process per core; a single thread (threads do not render in parallel)."""
    if kind == "thread":
        return 1
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


@dataclass
class _Channel:
    """One session's outstanding requests on its worker, answered in order."""

    opened: asyncio.Future
    lost: asyncio.Future  # fails if the worker dies while the session is open
    frames: deque = field(default_factory=deque)
    closed: asyncio.Future | None = None

    def fail(self, exc: BaseException) -> None:
        for fut in (self.opened, self.lost, *self.frames, self.closed):
            if fut is not None and not fut.done():
                fut.set_exception(exc)
                fut.exception()  # retrieved: a session that no longer waits logs nothing
        self.frames.clear()


class WorkerHandle:
    """The server's side of one render worker."""

    def __init__(self, number: int, kind: str, engine_args: tuple, animator=None):
        self.number, self.kind, self.engine_args, self.animator = number, kind, engine_args, animator
        self.sessions: dict[str, _Channel] = {}
        self.alive = False
        self.on_death = None  # callable(handle), set by the pool
        self.pid: int | None = None
        self._outbox: queue.SimpleQueue = queue.SimpleQueue()
        self._ready: asyncio.Future | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._process = None
        # One thread at a time waits for the worker process: the reader (after the pipe ends) and
        # `stop` both do, and of two concurrent waits one may find the process reaped by the
        # other and take it for still running (a clean stop then logged as a hang, and killed).
        self._reaping = threading.Lock()
        self._threads: list[threading.Thread] = []

    # ---- start and stop ---------------------------------------------------------------
    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._ready = self._loop.create_future()
        if self.kind == "process":
            await self._loop.run_in_executor(None, self._start_process)
        else:
            self._spawn_thread(f"render-worker-{self.number}", self._thread_main)
        await asyncio.wait_for(self._ready, START_TIMEOUT)
        self.alive = True

    def _start_process(self) -> None:
        # Forked from multiprocessing's fork server, which imports the renderer and loads the face once
        # (`render_preload`) and never draws: never a fork of this process (its threads) nor of one
        # holding GL.  The workers share the pages of that import (8 live sessions: 351 MB against 400
        # with a fresh interpreter each), and a replacement for a crashed worker starts in
        # milliseconds, not an import's second.  A worker's environment is the server's when the
        # first worker started (the workers read none).
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload([WORKER_MODULE])
        ours, theirs = ctx.Pipe()
        self._process = ctx.Process(target=_worker_process, args=(theirs, self.engine_args), daemon=True,
                                    name=f"render-worker-{self.number}")
        self._process.start()
        theirs.close()  # only the worker holds its end: the server's death closes the pipe
        self.pid = self._process.pid
        self._spawn_thread(f"render-send-{self.number}", self._send_loop, ours)
        self._spawn_thread(f"render-read-{self.number}", self._read_loop, ours)

    def _spawn_thread(self, name: str, target, *args) -> None:
        thread = threading.Thread(target=target, args=args, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)

    def _thread_main(self) -> None:
        from .worker import serve
        try:
            serve(self._outbox.get, self._deliver, self.engine_args, self.animator)
        finally:
            self._deliver(("exited", None))

    def _send_loop(self, conn) -> None:
        while (message := self._outbox.get()) is not None:
            try:
                conn.send(message)
            except (OSError, ValueError):
                return  # the worker is gone: the reader reports it

    def _read_loop(self, conn) -> None:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                break
            self._deliver(message)
        code = self._reap(5)
        self._outbox.put(None)  # stop the sender
        how = f"signal {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit code {code}"
        self._deliver(("exited", f"render worker {self.pid} died ({how})"))

    def _reap(self, timeout: float | None) -> int | None:
        """Wait up to `timeout` s for the worker process to end: its exit code, None while it runs."""
        with self._reaping:
            self._process.join(timeout)
            return self._process.exitcode

    def _deliver(self, message: tuple) -> None:
        try:
            self._loop.call_soon_threadsafe(self._on_message, message)
        except RuntimeError:  # the server's loop is closed: nobody is waiting any more
            pass

    async def stop(self) -> None:
        """Close every session still open on the worker, then end it."""
        self.alive = False
        if self._loop is None:
            return  # never started
        self._outbox.put(("stop",))
        if self.kind == "process":
            self._outbox.put(None)
        await self._loop.run_in_executor(None, self._join)

    def _join(self) -> None:
        if self._process is not None:  # its pipe threads are daemons and end with the pipe
            if self._reap(STOP_TIMEOUT) is None:
                log.error("render worker %s did not stop in %.0f s; killed", self.pid, STOP_TIMEOUT)
                self._process.kill()
                self._reap(None)
            return
        for thread in self._threads:
            thread.join(STOP_TIMEOUT)

    # ---- answers ----------------------------------------------------------------------
    def _on_message(self, message: tuple) -> None:
        kind, sid = message[0], message[1]
        if kind == "ready":
            self._ready.set_result(None)
        elif kind == "failed":
            self._ready.set_exception(RuntimeError(f"render worker {self.number} failed to start: {sid}"))
        elif kind == "exited":
            self._died(sid or f"render worker {self.number} ended")
        elif sid in self.sessions:
            self._answer(self.sessions[sid], message)

    def _answer(self, channel: _Channel, message: tuple) -> None:
        kind = message[0]
        if kind == "opened":
            _settle(channel.opened, message[2], None)
        elif kind == "done" and channel.frames:
            _settle(channel.frames.popleft(), message[4], message[3])
        elif kind == "closed":
            self.sessions.pop(message[1], None)
            _settle(channel.lost, None, None)
            _settle(channel.closed, None, message[2])

    def _died(self, reason: str) -> None:
        was_alive, self.alive = self.alive, False
        if self._ready is not None and not self._ready.done():
            self._ready.set_exception(RuntimeError(reason))
        for channel in self.sessions.values():
            channel.fail(WorkerDied(reason))
        self.sessions.clear()
        if was_alive:
            log.error("%s; its sessions end", reason)
            if self.on_death is not None:
                self.on_death(self)

    # ---- requests ---------------------------------------------------------------------
    @property
    def load(self) -> int:
        return len(self.sessions)

    def open(self, sid: str, spec: OutputSpec) -> asyncio.Future:
        """Resolves once the session's outputs are open; its channel's ``lost`` fails if the worker dies."""
        channel = _Channel(self._loop.create_future(), self._loop.create_future())
        self.sessions[sid] = channel
        if not self.alive:
            channel.fail(WorkerDied("render worker is not running"))
        self._outbox.put(("open", sid, spec))
        return channel.opened

    def lost(self, sid: str) -> asyncio.Future | None:
        channel = self.sessions.get(sid)
        return channel.lost if channel is not None else None

    def submit(self, sid: str, index: int, frame) -> asyncio.Future:
        """Resolves to the image (when the session keeps images) or None once the frame is written."""
        fut = self._loop.create_future()
        channel = self.sessions.get(sid)
        if channel is None or not self.alive:
            fut.set_exception(WorkerDied("render worker is not running"))
            return fut
        channel.frames.append(fut)
        self._outbox.put(("frame", sid, index, frame))
        return fut

    def close(self, sid: str) -> asyncio.Future:
        """Resolves to the session's stats once its outputs are closed."""
        fut = self._loop.create_future()
        channel = self.sessions.get(sid)
        if channel is None or not self.alive:
            fut.set_result({})
            return fut
        channel.closed = fut
        self._outbox.put(("close", sid))
        return fut


def _settle(fut: asyncio.Future | None, error: str | None, value) -> None:
    if fut is None or fut.done():
        return
    if error is not None:
        fut.set_exception(SessionFailed(error))
    else:
        fut.set_result(value)


class RenderPool:
    """``size`` render workers of one ``kind``; `assign` picks the least loaded for a new session."""

    def __init__(self, engine_args: tuple, size: int | None = None, kind: str = "process", animator=None):
        if kind not in WORKER_KINDS:
            raise ValueError(f"workers must be one of {WORKER_KINDS}, not {kind!r}")
        self.engine_args, self.kind, self.animator = engine_args, kind, animator
        self.size = size or default_worker_count(kind)
        self.workers: list[WorkerHandle] = []
        self._numbers = 0
        self._closing = False
        self._replacing: set[asyncio.Task] = set()
        self.replaced = 0  # workers started again after one died

    async def start(self) -> None:
        self.workers = [self._new() for _ in range(self.size)]
        started = await asyncio.gather(*(w.start() for w in self.workers), return_exceptions=True)
        failed = [r for r in started if isinstance(r, BaseException)]
        if failed:
            await self.close()
            raise failed[0]
        log.info("%d render worker(s) (%s) ready%s", self.size, self.kind,
                 ": pids " + ", ".join(str(w.pid) for w in self.workers) if self.kind == "process" else "")

    def _new(self) -> WorkerHandle:
        self._numbers += 1
        handle = WorkerHandle(self._numbers, self.kind, self.engine_args, self.animator)
        handle.on_death = self._on_death
        return handle

    def assign(self) -> WorkerHandle:
        alive = [w for w in self.workers if w.alive]
        if not alive:
            raise WorkerDied("no render worker is running")
        return min(alive, key=lambda w: w.load)

    def _on_death(self, dead: WorkerHandle) -> None:
        if self._closing:
            return
        task = asyncio.ensure_future(self._replace(dead))
        self._replacing.add(task)
        task.add_done_callback(self._replacing.discard)

    async def _replace(self, dead: WorkerHandle) -> None:
        fresh = self._new()
        try:
            await fresh.start()
        except Exception as exc:
            log.error("could not start a render worker to replace %s: %s", dead.pid or dead.number, exc)
            return
        if self._closing:
            await fresh.stop()
            return
        self.workers = [fresh if w is dead else w for w in self.workers]
        self.replaced += 1
        log.info("render worker %s replaced by %s", dead.pid or dead.number, fresh.pid or fresh.number)

    def pids(self) -> list[int]:
        return [w.pid for w in self.workers if w.pid is not None and w.alive]

    async def close(self) -> None:
        self._closing = True
        for task in list(self._replacing):
            task.cancel()
        await asyncio.gather(*self._replacing, return_exceptions=True)
        await asyncio.gather(*(w.stop() for w in self.workers), return_exceptions=True)
