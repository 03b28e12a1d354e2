"""The synthesizer's TCP server: several sessions at once, each rendered to DIR/<id>.mp4 + .faps.csv.

`SynthesizerServer` keeps its sessions' handler tasks, puts a timeout on each
handshake, contains a failing session (logged; the others carry on), and closes in
order — stop accepting, end the sessions (each closes its outputs), wait — idempotently.

Library use::

    server = SynthesizerServer("out", port=0)
    await server.start(); print(server.port)
    ...
    await server.close(); print(server.stats())

or from synchronous code ``port, stop = run_in_thread("out")`` ... ``stats = stop()``.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from . import defaults, event_loop
from .access import Access, OpenDoorRefused, clear_text_warning, is_loopback, refusal
from .events import SessionEvents
from .default_model import default_fingerprint
from .refusal_log import RefusalLog
from .render_pool import RenderPool
from .results import SessionResult, aggregate_stats
from .session import SessionConfig, run_session
from .stall import STALL_WINDOW
from .preview_hub import PreviewHub

log = logging.getLogger(__name__)

if TYPE_CHECKING:  # the server itself never draws: the face and the renderer load in its workers
    from .pipeline import FaceAnimator

MAX_PENDING_PER_ADDRESS = 32  # handshakes in progress from one address; more are closed at once


class SynthesizerServer:
    def __init__(self, out_dir: Path | str, host: str = defaults.HOST, port: int = defaults.PORT, *,
                 width: int = defaults.WIDTH, height: int = defaults.HEIGHT, antialias: str = defaults.ANTIALIAS,
                 idle_timeout: float = defaults.IDLE_TIMEOUT_S, handshake_timeout: float = defaults.HANDSHAKE_TIMEOUT_S,
                 frames_dir: Path | str | None = None, max_sessions: int = defaults.MAX_SESSIONS,
                 preview_port: int | None = None, preview_host: str | None = None,
                 fingerprint: bytes | None = None, animator: FaceAnimator | None = None,
                 workers: str = "process", render_workers: int | None = None, stall_window: float = STALL_WINDOW,
                 max_pending_per_address: int = MAX_PENDING_PER_ADDRESS, web: tuple[str, int] | None = None,
                 arkit_csv: bool = False, vmc: tuple[str, int] | None = None, access: Access = Access()):
        self.access = access  # the token the session port requires, its TLS (both optional)
        self.config = SessionConfig(Path(out_dir), width, height, antialias, idle_timeout, handshake_timeout,
                                    Path(frames_dir) if frames_dir is not None else None, stall_window=stall_window,
                                    arkit_csv=arkit_csv, vmc=vmc)
        self.host, self.port = host, port
        self.max_sessions = max_sessions
        self.max_pending_per_address = max_pending_per_address
        self.fingerprint = fingerprint if fingerprint is not None else default_fingerprint()
        # Render workers, started with the server: processes build their own face; threads may share one.
        self.pool = RenderPool((width, height, antialias), render_workers, workers, animator)
        self.animator = animator  # for the browser viewer's avatar (built when it is asked for)
        self.events = SessionEvents()  # live sessions' header, frames and end, for the viewers
        self.web = self._web_viewer(web) if web is not None else None
        self.preview_hub = PreviewHub() if preview_port is not None else None
        preview_host = preview_host or defaults.HOST  # the preview binds loopback unless told otherwise
        self.preview = self._preview(preview_host, preview_port) if self.preview_hub is not None else None
        self.results: list[SessionResult] = []
        self.refusals = RefusalLog(log)  # refused connections, one line per address and kind a second
        self._tasks: set[asyncio.Task] = set()
        self._server: asyncio.base_events.Server | None = None
        self._counter = 0
        self._closed = False
        self._live = 0  # accepted sessions: those holding a slot (handshakes do not)
        self._pending: Counter[str] = Counter()  # connections in the handshake, by peer address
        self._stopping: asyncio.Event | None = None

    @property
    def preview_port(self) -> int | None:
        return self.preview.port if self.preview else None

    @property
    def web_port(self) -> int | None:
        return self.web.port if self.web else None

    def _preview(self, host: str, port: int):
        """The MJPEG preview of the live sessions (`preview`; OpenCV encodes its JPEGs)."""
        from .preview import PreviewServer
        return PreviewServer(self.preview_hub, host, port, token=_beyond(host, self.access), tls=self.access.tls)

    def _web_viewer(self, web: tuple[str, int]):
        """The browser viewer, fed by `events`; its avatar is built from this server's own face and model."""
        from .gltf_export import build_glb
        from .pipeline import FaceAnimator
        from .web.server import WebViewer
        a = self.animator = self.animator or FaceAnimator()
        viewer = WebViewer(build_glb(a.face, a.rig, a.synthesizer, self.fingerprint), *web,
                           token=_beyond(web[0], self.access), tls=self.access.tls)
        self.events.add(viewer)
        return viewer

    def listeners(self) -> dict[str, str]:
        """Each listener's flag and the host it binds (what the open-doors policy looks at)."""
        hosts = {"--listen": self.host} if self.port is not None else {}  # None: no TCP listener
        if self.preview is not None:
            hosts["--preview"] = self.preview.host
        if self.web is not None:
            hosts["--web"] = self.web.host
        return hosts

    async def start(self) -> None:
        """Refuse an open door (`OpenDoorRefused`: a listener beyond loopback without a token), bind
        (a taken port fails here, at once), start the render workers and the preview, then accept:
        the first session is answered without waiting for a worker."""
        if (why := refusal(self.listeners(), self.access)) is not None:
            raise OpenDoorRefused(why)
        if (warning := clear_text_warning(self.listeners(), self.access)) is not None:
            log.warning("%s", warning)
        self._stopping = asyncio.Event()
        self.config.out_dir.mkdir(parents=True, exist_ok=True)
        if self.web is not None:  # first: a viewer that cannot start (its files missing) stops us before we listen
            await self.web.start()
        if self.port is not None:  # None: no TCP listener (sessions come another way: `synthesizer.broker`)
            tls = {} if self.access.tls is None else {  # the TLS handshake gets the header's deadline
                "ssl": self.access.tls, "ssl_handshake_timeout": self.config.handshake_timeout}
            self._server = await asyncio.start_server(self._handle, self.host, self.port, start_serving=False,
                                                      **tls)
            self.port = self._server.sockets[0].getsockname()[1]
        try:
            await self.pool.start()
            if self.preview is not None:
                await self.preview.start()
        except BaseException:
            if self._server is not None:
                self._server.close()
            await self.pool.close()
            if self.web is not None:
                await self.web.close()
            raise
        if self._server is not None:
            await self._server.start_serving()
            log.info("synthesizer listening on %s:%d, writing to %s", self.host, self.port, self.config.out_dir)

    async def serve_stream(self, reader, writer, session_id: str | None = None, authenticated: bool = False) -> None:
        """Serve one session from any byte stream with a StreamReader/StreamWriter's surface (a TCP
        connection, a broker's subject: `synthesizer.broker.link`) to its end, as one of this
        server's sessions; ``session_id`` names it (None: the server's own naming).  ``authenticated``:
        the transport has checked the peer's credential itself (a broker's token), so the header
        need not carry the token."""
        await self._handle(reader, writer, session_id, authenticated)

    def has_room(self) -> bool:
        """Whether one more session would be accepted now (not BUSY)."""
        return self._live < self.max_sessions

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                      session_id: str | None = None, authenticated: bool = False) -> None:
        task = asyncio.current_task()
        self._tasks.add(task)  # type: ignore[arg-type]
        self._counter += 1
        address = str((writer.get_extra_info("peername") or ("?",))[0])
        slot = _Slot(self, address)
        try:
            if self._pending[address] > self.max_pending_per_address:
                self.refusals.log(logging.WARNING, (address, "pending"),
                                  "%s: more than %d handshakes pending from this address; closing",
                                  address, self.max_pending_per_address)
                return
            await run_session(reader, writer, self.config, self.fingerprint, self._counter, self.pool,
                              self.preview_hub, reserve=slot.reserve, on_result=self.results.append,
                              stopping=self._stopping, events=self.events,
                              token=None if authenticated else self.access.token, session_id=session_id,
                              refusals=self.refusals)
        except asyncio.CancelledError:
            pass
        except Exception:  # contain it: this session is over, the server is not
            log.exception("session handler crashed")
        finally:
            slot.release()
            self._tasks.discard(task)  # type: ignore[arg-type]
            writer.close()

    async def close(self, grace: float = 30.0) -> None:
        """Stop accepting; let every session render what has already arrived and close its outputs
        (playable); after ``grace`` seconds cancel what is left (outputs still closed)."""
        if self._closed:
            return
        self._closed = True
        if self._server is not None:
            self._server.close()
        if self._stopping is not None:
            self._stopping.set()
        tasks = list(self._tasks)
        if tasks:
            _, late = await asyncio.wait(tasks, timeout=grace)
            for task in late:
                task.cancel()
            await asyncio.gather(*late, return_exceptions=True)
        if self._server is not None:
            await self._server.wait_closed()
        await self.pool.close()
        if self.preview is not None:
            await self.preview.close()
        if self.web is not None:
            await self.web.close()
        self.refusals.flush()
        log.info("synthesizer closed after %d session(s)", len(self.results))

    async def wait_idle(self, timeout: float) -> bool:
        """Until no session is running (True) or the timeout passes (False)."""
        deadline = time.monotonic() + timeout
        while self._tasks and time.monotonic() < deadline:
            await asyncio.wait(list(self._tasks), timeout=max(0.0, deadline - time.monotonic()))
        return not self._tasks

    def stats(self) -> dict:
        """``{"frames", "fps", "stage_ms", "sessions"}`` over every finished session."""
        return aggregate_stats(self.results)


def _beyond(host: str, access: Access) -> str | None:
    """The token an HTTP listener on ``host`` asks for: the server's, unless it listens on loopback only."""
    return None if is_loopback(host) else access.token


class _Slot:
    """One connection's claim: a pending handshake from its address until `reserve` turns it
    into one of the server's ``max_sessions`` session slots (or finds none free)."""

    def __init__(self, server: SynthesizerServer, address: str):
        self.server, self.address = server, address
        self.pending, self.held = True, False
        server._pending[address] += 1

    def reserve(self) -> bool:
        self._end_pending()
        if self.server._live >= self.server.max_sessions:
            return False
        self.server._live += 1
        self.held = True
        return True

    def _end_pending(self) -> None:
        if self.pending:
            self.pending = False
            self.server._pending[self.address] -= 1
            if not self.server._pending[self.address]:
                del self.server._pending[self.address]

    def release(self) -> None:
        self._end_pending()
        if self.held:
            self.held = False
            self.server._live -= 1


def run_in_thread(out_dir: Path | str, host: str = "127.0.0.1", port: int = 0, **kwargs):
    """Run a `SynthesizerServer` on its own event loop thread.

    Returns ``(port, stop)``; ``stop()`` closes the server (sessions' outputs closed) and
    returns its `stats`.  ``kwargs`` go to `SynthesizerServer` (e.g. ``preview_port=0``);
    the server object is ``stop.server``.  The loop is ``serve``'s (`event_loop`), so that a
    server run this way is the one a user runs.
    """
    ready = threading.Event()
    box: dict = {}
    new_loop = event_loop.loop_factory()

    def main() -> None:
        loop = new_loop()
        box["loop"] = loop
        try:
            server = SynthesizerServer(out_dir, host, port, **kwargs)
            loop.run_until_complete(server.start())
            box["server"] = server
        except BaseException as exc:
            box["error"] = exc
            ready.set()
            loop.close()
            return
        ready.set()
        loop.run_forever()
        loop.run_until_complete(server.close())
        loop.close()

    thread = threading.Thread(target=main, name="synthesizer-server", daemon=True)
    thread.start()
    ready.wait()
    if "error" in box:
        raise box["error"]
    server: SynthesizerServer = box["server"]

    def stop() -> dict:
        loop = box["loop"]
        if not loop.is_closed():
            loop.call_soon_threadsafe(loop.stop)
        thread.join()
        return server.stats()

    stop.server = server  # type: ignore[attr-defined]
    return server.port, stop
