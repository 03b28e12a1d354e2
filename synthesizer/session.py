"""One live session: a connection's bytes -> decoder events -> a render worker -> sinks.

The asyncio side only reads the socket, feeds `protocol.decoder.StreamDecoder`, answers
the header (`handshake`) and hands frames to the session's render worker; it never
renders.  The worker owns the GL context and the session's file sinks, so frames are
drawn and written in order.  At most ``window`` frames are in flight: when the worker
falls behind the session stops reading the socket (TCP backpressure slows the sender) —
the video keeps every frame, none is dropped.

`LiveSession.run` is the steps in order: handshake, stream, finish.  Its states and
why it ended live in `session_state.SessionLifecycle`, the only place they change.
Every way an accepted session can end — the peer closes, sends garbage, stalls,
vanishes, or the server shuts down — goes through `_finish`, which waits for the frames
in flight and closes the sinks, so the MP4 is always playable.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from protocol.decoder import NEED_DATA, FrameReceived, StreamDecoder, StreamEnded
from protocol.errors import RemoteProtocolError
from protocol.header import SessionHeader
from protocol.reply import Accept, Reject

from .handshake import HandshakeFailed, answer, describe, judge_header, outputs_unavailable, read_header
from .stage_timer import StageTimer
from . import defaults
from .session_outputs import OutputSpec
from .events import SessionEvents, SessionInfo
from .refusal_log import RefusalLog
from .render_pool import RenderPool, WorkerDied
from .session_rendering import SessionRendering
from .results import SessionResult
from .session_state import EndReason, SessionLifecycle, State
from .preview_hub import PreviewHub
from .stall import STALL_WINDOW, StallMeter

log = logging.getLogger(__name__)


@dataclass
class SessionConfig:
    out_dir: Path
    width: int = defaults.WIDTH
    height: int = defaults.HEIGHT
    antialias: str = defaults.ANTIALIAS
    idle_timeout: float = defaults.IDLE_TIMEOUT_S
    handshake_timeout: float = defaults.HANDSHAKE_TIMEOUT_S
    frames_dir: Path | None = None  # PNGs under frames_dir/<session-id>/
    window: int = 8  # frames in flight between the socket and the renderer
    stall_window: float = STALL_WINDOW  # s: a peer far below its declared rate this long is stalled (0: never)
    read_size: int = 1 << 16
    arkit_csv: bool = False  # also OUT/<id>.arkit.csv: ARKit blendshape weights (`synthesizer.arkit`)
    vmc: tuple[str, int] | None = None  # also each frame to this VMC receiver (`synthesizer.vmc`)


def output_paths(out_dir: Path, session_id: str) -> tuple[Path, Path]:
    """Where a session's video and FAP CSV go: OUT/<id>.mp4 and OUT/<id>.faps.csv."""
    return out_dir / f"{session_id}.mp4", out_dir / f"{session_id}.faps.csv"


_NAME = re.compile(r"[^A-Za-z0-9_.-]+")


def session_id_for(name: str | None, counter: int) -> str:
    """A file-name-safe, unique id: date-time, a counter, and the header's session name if any."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    clean = _NAME.sub("_", name or "").strip("._")[:40]
    return f"{stamp}-{counter:03d}" + (f"-{clean}" if clean else "")


DRAIN_WAIT = 0.1  # s: at shutdown, a peer that sends nothing for this long is done
DRAIN_LIMIT = 1.0  # s: and a peer that keeps sending gets this long after the stop, no more
STALL_CHECK = 0.5  # s: how often a quiet socket's session is checked for a stall


class _RenderFailed(Exception):
    """A frame handed to the worker failed (``cause``): the session ends, the server does not."""

    def __init__(self, cause: BaseException):
        super().__init__(repr(cause))
        self.cause = cause


class LiveSession:
    """Serves one connection to its end (see the module docstring)."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, config: SessionConfig,
                 fingerprint: bytes, counter: int, pool: RenderPool, preview: PreviewHub | None = None,
                 reserve: Callable[[], bool] = lambda: True, stopping: asyncio.Event | None = None,
                 events: SessionEvents | None = None, token: str | None = None, session_id: str | None = None,
                 refusals: RefusalLog | None = None):
        self.reader, self.writer, self.config = reader, writer, config
        self._token = token  # the header must carry it (None: no token required)
        self.session_id = session_id  # None: named by `session_id_for` when accepted
        self.events = events or SessionEvents()  # who watches: opened, each frame's bytes, closed
        self.fingerprint, self.counter, self.pool, self.preview = fingerprint, counter, pool, preview
        self.reserve = reserve  # takes a session slot for an accepted header (False: none free)
        self.refusals = refusals or RefusalLog(log, interval=0.0)  # (interval 0: every line)
        self.stopping = stopping or asyncio.Event()
        self.peer = "%s:%s" % (writer.get_extra_info("peername") or ("?", "?"))[:2]
        self.lifecycle = SessionLifecycle()
        self.decoder = StreamDecoder()
        self.decode_timer = StageTimer()
        self.result: SessionResult | None = None
        self.rendering: SessionRendering | None = None
        self.pending: deque[asyncio.Future] = deque()  # frames handed to the worker, oldest first
        self._read: asyncio.Future | None = None  # a socket read carried over into the drain
        self._drain_deadline = 0.0
        self.stall: StallMeter | None = None  # from Accept on
        self.fps = 0.0
        self.log: logging.LoggerAdapter | logging.Logger = log

    async def run(self, on_result=None) -> SessionResult | None:
        """The session's result once its outputs are closed (None if it was never accepted)."""
        header = await self._handshake()
        if header is None:
            return None
        cancelled = False
        if await self._open(header):
            cancelled = await self._stream_to_end()
        if on_result is not None:
            on_result(self.result)
        if cancelled:
            raise asyncio.CancelledError
        return self.result

    # ---- handshake --------------------------------------------------------------------
    async def _handshake(self) -> SessionHeader | None:
        """The header, judged; None if the session is refused (answered and logged)."""
        try:
            header = await read_header(self.reader, self.decoder, self.config.read_size,
                                       self.config.handshake_timeout)
        except HandshakeFailed as exc:
            await self._refuse(exc.reply, str(exc), exc.level)
            return None
        reply = judge_header(header, self.fingerprint, self.reserve, self._token)
        if isinstance(reply, Reject):
            await self._refuse(reply, f"session rejected {describe(reply)}", logging.WARNING)
            return None
        self.lifecycle.advance(State.OPENING)
        return header

    async def _refuse(self, reply: Reject | None, message: str, level: int) -> None:
        self.lifecycle.advance(State.REFUSED)
        kind = reply.code if reply is not None else "no reply"
        self.refusals.log(level, (self.peer.rsplit(":", 1)[0], kind), "%s: %s", self.peer, message)
        if reply is not None:
            try:
                await answer(self.writer, reply)
            except ConnectionError:
                pass
        self.writer.close()

    async def _open(self, header: SessionHeader) -> bool:
        """Open the session's outputs, then answer: Accept, or Reject with the reason they cannot
        be opened (the result records it).  False if the session does not go on."""
        sid = self.session_id or session_id_for(header.session_name, self.counter)
        self.result = SessionResult(sid, self.peer)
        self.log = logging.LoggerAdapter(log, {"session": sid})
        mp4, csv = output_paths(self.config.out_dir, sid)
        self.result.mp4, self.result.csv = mp4, csv
        frames_dir = self.config.frames_dir / sid if self.config.frames_dir is not None else None
        spec = OutputSpec(mp4, header.fps, csv, frames_dir, keep_images=self.preview is not None,
                          arkit=mp4.with_suffix(".arkit.csv") if self.config.arkit_csv else None, vmc=self.config.vmc)
        try:
            self.rendering = SessionRendering(self.pool.assign(), sid, spec, self.preview)
            await self.rendering.open()
        except Exception as exc:  # SessionFailed (the outputs), WorkerDied
            self.result.ok, self.result.reason = False, f"could not open outputs: {exc}"
            await self._refuse(outputs_unavailable(exc), f"{sid}: {self.result.reason}", logging.ERROR)
            return False
        self.lifecycle.advance(State.STREAMING)
        # a watcher never sees the session's token (as a recording never holds it)
        self.events.opened(SessionInfo(sid, header.without_token(), header.without_token().encode(), self.peer))
        self.stall = StallMeter(header.fps, self.config.stall_window)
        self.fps = header.fps
        self.log.info("session %s from %s: %.2f fps%s", sid, self.peer, header.fps,
                      f", name {header.session_name!r}" if header.session_name else "")
        try:
            await answer(self.writer, Accept())
        except ConnectionError as exc:
            self.lifecycle.end(EndReason.VANISHED, f"{exc.__class__.__name__} before Accept")
        return True

    # ---- streaming --------------------------------------------------------------------
    async def _stream_to_end(self) -> bool:
        """Stream until the session ends, then finish it; True if this task was cancelled."""
        cancelled = False
        try:
            while self.lifecycle.state is not State.CLOSING and await self._dispatch_events():
                chunk = await self._next_chunk()
                if chunk is None:
                    break
                self.decoder.receive_data(chunk)
        except RemoteProtocolError as exc:
            self.lifecycle.end(EndReason.MALFORMED, str(exc))
        except ConnectionError as exc:
            self.lifecycle.end(EndReason.VANISHED, exc.__class__.__name__)
        except _RenderFailed as exc:
            died = isinstance(exc.cause, WorkerDied)
            self.lifecycle.end(EndReason.WORKER_DIED if died else EndReason.RENDER_FAILED, str(exc.cause))
        except asyncio.CancelledError:
            self.lifecycle.end(EndReason.SHUTDOWN)
            cancelled = True
        except Exception as exc:  # a bug of ours: end this session, keep the server
            self.lifecycle.end(EndReason.INTERNAL, repr(exc))
            self.log.exception("%s: session failed", self.result.session_id)
        finally:
            cancelled = await self._finish() or cancelled
        return cancelled

    async def _dispatch_events(self) -> bool:
        """Hand every complete frame to the worker; False once the stream has ended."""
        while True:
            t0 = time.perf_counter()
            event = self.decoder.next_event()
            if event is NEED_DATA:
                return True
            if isinstance(event, FrameReceived):
                self.decode_timer.add("decode", time.perf_counter() - t0)
                self.stall.received()
                self.events.frame(self.result.session_id, event.index, event.raw)
                await self._submit(event)
            elif isinstance(event, StreamEnded):
                tail = event.truncated_bytes
                self.lifecycle.end(EndReason.PEER_CLOSED,
                                   f"{tail} trailing bytes of an incomplete frame ignored" if tail else "")
                return False

    async def _submit(self, event: FrameReceived) -> None:
        self.pending.append(self.rendering.submit(event.index, event.frame))
        while len(self.pending) >= self.config.window:  # backpressure: stop reading the socket
            fut = self.pending.popleft()
            t0 = time.monotonic()
            try:
                await fut
                self.stall.paused(time.monotonic() - t0)
            except asyncio.CancelledError:
                if not fut.done():
                    self.pending.appendleft(fut)  # still the worker's: _finish waits for it
                raise
            except Exception as exc:
                raise _RenderFailed(exc) from None

    async def _next_chunk(self) -> bytes | None:
        """The next bytes (b"" at end of stream), or None once the session must end (the ending
        recorded): idle too long, or the server stopping and the bytes on their way are in."""
        if self.lifecycle.state is State.STREAMING:
            chunk = await self._read_unless_stopped()
            if self.lifecycle.state is not State.DRAINING:
                return chunk
        return await self._read_draining()

    async def _read_unless_stopped(self) -> bytes | None:
        """The next chunk, or None when the session ends (idle, stalled) or the server stops."""
        loop = asyncio.get_running_loop()
        read = asyncio.ensure_future(self.reader.read(self.config.read_size))
        stop = asyncio.ensure_future(self.stopping.wait())
        failed = asyncio.ensure_future(self.rendering.failed.wait())
        idle_until = loop.time() + self.config.idle_timeout
        try:
            while True:
                wait = min(idle_until - loop.time(), STALL_CHECK)
                done, _ = await asyncio.wait({read, stop, failed}, timeout=max(wait, 0.0),
                                             return_when=asyncio.FIRST_COMPLETED)
                if failed in done:  # the worker died or this session's outputs failed
                    raise _RenderFailed(self.rendering.failure)
                if read in done:
                    return read.result()
                if stop in done:  # render what is already on its way, then end
                    self._read, read = read, None
                    self._drain_deadline = loop.time() + DRAIN_LIMIT
                    self.lifecycle.advance(State.DRAINING)
                    return None
                if self.stall.stalled():
                    self.lifecycle.end(EndReason.STALLED, self.stall.describe(self.fps))
                    return None
                if loop.time() >= idle_until:
                    self.lifecycle.end(EndReason.IDLE, f"idle for {self.config.idle_timeout:g} s")
                    return None
        finally:
            stop.cancel()
            failed.cancel()
            if read is not None and not read.done():
                read.cancel()

    async def _read_draining(self) -> bytes | None:
        read, self._read = self._read or asyncio.ensure_future(self.reader.read(self.config.read_size)), None
        wait = min(DRAIN_WAIT, self._drain_deadline - asyncio.get_running_loop().time())
        try:
            if wait <= 0:
                raise asyncio.TimeoutError
            return await asyncio.wait_for(read, wait)
        except (TimeoutError, asyncio.TimeoutError):
            read.cancel()
            self.lifecycle.end(EndReason.SHUTDOWN)
            return None

    # ---- the end ----------------------------------------------------------------------
    async def _finish(self) -> bool:
        """Finish the frames in flight, close the outputs, settle the result; True if cancelled."""
        self.writer.close()
        cancelled = await self._settle_pending()
        try:
            await asyncio.shield(self.rendering.close(self.result))
        except asyncio.CancelledError:
            cancelled = True
        except Exception as exc:  # e.g. the render process died: report it, keep the server
            self.lifecycle.end(EndReason.OUTPUT_FAILED, repr(exc))
            self.log.error("%s: closing the outputs failed: %r", self.result.session_id, exc)
        if self.lifecycle.ending is None:  # cannot happen: every way out records one
            self.lifecycle.end(EndReason.INTERNAL, "session ended without a reason")
        self.lifecycle.advance(State.DONE)
        r = self.result
        r.ok, r.reason = self.lifecycle.ending.ok, str(self.lifecycle.ending)
        r.timer.merge(self.decode_timer)
        self.events.closed(r.session_id, r.reason)
        (self.log.info if r.ok else self.log.warning)("session %s ended after %d frames: %s",
                                                      r.session_id, r.frames, r.reason)
        return cancelled

    async def _settle_pending(self) -> bool:
        """Wait for every frame handed over (the worker renders them whatever happens to this
        task, so the video stays whole); True if this task was cancelled meanwhile."""
        cancelled = False
        for fut in self.pending:
            while True:
                try:
                    await asyncio.shield(fut)
                except asyncio.CancelledError:
                    if fut.done():  # the frame's own future was cancelled (cannot happen)
                        break
                    cancelled = True
                    continue
                except WorkerDied as exc:
                    self.lifecycle.end(EndReason.WORKER_DIED, str(exc))
                except Exception as exc:
                    self.lifecycle.end(EndReason.RENDER_FAILED, str(exc))
                break
        self.pending.clear()
        return cancelled


async def run_session(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, config: SessionConfig,
                      fingerprint: bytes, counter: int, pool: RenderPool, preview: PreviewHub | None = None,
                      reserve: Callable[[], bool] = lambda: True, on_result=None,
                      stopping: asyncio.Event | None = None,
                      events: SessionEvents | None = None, token: str | None = None,
                      session_id: str | None = None, refusals: RefusalLog | None = None) -> SessionResult | None:
    """Serve one connection to its end; returns what happened (None if it was never accepted).
    A refusal is logged through ``refusals`` (the server's: a flood is not logged line by line).

    When ``stopping`` is set (the server shuts down) the session waits for no new bytes: it
    renders what has already arrived (a pause of ``DRAIN_WAIT``, or ``DRAIN_LIMIT`` after the
    stop, ends it), then closes its outputs.  ``events`` hears the session open (once its
    outputs are open), every frame's wire bytes as they are decoded, and its end (`synthesizer.events`).
    """
    session = LiveSession(reader, writer, config, fingerprint, counter, pool, preview, reserve, stopping, events,
                          token, session_id, refusals)
    return await session.run(on_result)

