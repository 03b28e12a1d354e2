"""One live session: a connection's bytes -> decoder events -> a render worker -> sinks.

The asyncio side only reads the socket, feeds `protocol.decoder.StreamDecoder`, answers
the header and hands frames to the session's `RenderWorker`; it never renders.  The
worker is one process (or one thread) that owns the session's GL context
(`FrameRenderer`) and its file sinks, so frames are drawn and written in order.  At most ``window`` frames are in flight:
when the worker falls behind the session stops reading the socket (TCP backpressure
slows the sender) — the video keeps every frame, none is dropped.

Every way a session can end — the peer closes, sends garbage, stalls, vanishes, or the
server shuts down — goes through one ``finally`` that waits for the frames in flight
and closes the sinks, so the MP4 is always playable.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import re
import signal
import time
from collections import deque
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from protocol.decoder import NEED_DATA, FrameReceived, HeaderReceived, StreamDecoder, StreamEnded
from protocol.errors import RemoteProtocolError
from protocol.header import Reject, RejectCode, check_header, reject_for

from .pipeline import FaceAnimator, FrameRenderer, StageTimer
from .sinks import PreviewHub, close_sinks, open_sinks

log = logging.getLogger(__name__)


@dataclass
class SessionConfig:
    out_dir: Path
    width: int = 640
    height: int = 480
    antialias: str = "fxaa"
    idle_timeout: float = 10.0
    handshake_timeout: float = 5.0
    frames_dir: Path | None = None  # PNGs under frames_dir/<session-id>/
    window: int = 8  # frames in flight between the socket and the renderer
    read_size: int = 1 << 16
    workers: str = "process"  # "process": a render process per session; "thread": a thread


@dataclass
class SessionResult:
    session_id: str
    peer: str
    frames: int = 0
    reason: str = ""
    ok: bool = True
    mp4: Path | None = None
    csv: Path | None = None
    timer: StageTimer = field(default_factory=StageTimer)
    first_frame_at: float | None = None  # perf_counter when the first frame started rendering
    last_frame_at: float | None = None  # ... and when the last one finished

    @property
    def fps(self) -> float:
        if not self.frames or self.first_frame_at is None or self.last_frame_at is None:
            return 0.0
        span = self.last_frame_at - self.first_frame_at
        return self.frames / span if span > 0 else 0.0

    def summary(self) -> dict:
        return {"session": self.session_id, "peer": self.peer, "frames": self.frames, "reason": self.reason,
                "ok": self.ok, "fps": round(self.fps, 2), "mp4": str(self.mp4) if self.mp4 else None,
                "csv": str(self.csv) if self.csv else None,
                "stage_ms": {k: round(v, 4) for k, v in self.timer.mean_ms().items()}}


def output_paths(config: SessionConfig, session_id: str) -> tuple[Path, Path]:
    """Where a session's video and FAP CSV go: OUT/<id>.mp4 and OUT/<id>.faps.csv."""
    return config.out_dir / f"{session_id}.mp4", config.out_dir / f"{session_id}.faps.csv"


def draw_frame(renderer: FrameRenderer, sinks: list, index: int, frame, result: SessionResult) -> np.ndarray:
    """The per-frame path every output shares (live sessions and replay): render, then every sink.
    Returns the (BGR) image."""
    t0 = time.perf_counter()
    if result.first_frame_at is None:
        result.first_frame_at = t0
    image, faps = renderer.render_frame(frame)
    t1 = time.perf_counter()
    for sink in sinks:
        sink.write(index, image, frame, faps)
    t2 = time.perf_counter()
    result.timer.add("write", t2 - t1)
    result.frames += 1
    result.last_frame_at = t2
    return image


class SessionRenderer:
    """One session's GL context, pipeline and file sinks, inside its worker (a thread or a process)."""

    def __init__(self, session_id: str, config: SessionConfig, fps: float, keep_images: bool,
                 animator: FaceAnimator | None = None):
        cfg = config
        self.result = SessionResult(session_id, "")
        self.keep_images = keep_images
        self.sinks: list = []
        self.renderer = FrameRenderer(cfg.width, cfg.height, channel_order="bgr", antialias=cfg.antialias,
                                      animator=animator, timer=self.result.timer)
        mp4, csv = output_paths(cfg, session_id)
        try:
            self.sinks = open_sinks(mp4, fps, (cfg.width, cfg.height), self.renderer.animator.synthesizer.amplitudes,
                                    csv_path=csv,
                                    frames_dir=cfg.frames_dir / session_id if cfg.frames_dir is not None else None)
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


def _process_open(session_id: str, config: SessionConfig, fps: float, keep_images: bool) -> None:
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
        ctx.set_forkserver_preload(["synthesizer.session"])
        return ctx
    return multiprocessing.get_context("spawn")


WORKER_KINDS = ("process", "thread")


class RenderWorker:
    """A session's renderer, off the event loop: in a process of its own (the default: moderngl
    holds the GIL while GL works, so render threads of one process do not run in parallel) or in
    a thread (cheaper to start, for tests and single sessions).  Frames run in order."""

    def __init__(self, result: SessionResult, config: SessionConfig, fps: float, animator: FaceAnimator,
                 preview: PreviewHub | None = None):
        self.result, self.config, self.fps, self.animator, self.preview = result, config, fps, animator, preview
        sid = result.session_id
        self.kind = config.workers
        if self.kind not in WORKER_KINDS:
            raise ValueError(f"workers must be one of {WORKER_KINDS}, not {self.kind!r}")
        if self.kind == "process":
            self._executor = ProcessPoolExecutor(max_workers=1, mp_context=process_context())
        else:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"render-{sid}")
        self._session: SessionRenderer | None = None  # thread kind only
        result.mp4, result.csv = output_paths(config, sid)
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
                stats = await asyncio.wrap_future(self._executor.submit(fn))
                r = self.result
                r.frames = stats.get("frames", r.frames)
                r.first_frame_at, r.last_frame_at = stats.get("first"), stats.get("last")
                timer = StageTimer()
                timer.total.update(stats.get("total", {}))
                timer.count.update(stats.get("count", {}))
                r.timer.merge(timer)
        finally:
            if self.preview is not None:
                self.preview.close(self.result.session_id)
            await loop.run_in_executor(None, self._executor.shutdown)  # reap the process


_NAME = re.compile(r"[^A-Za-z0-9_.-]+")


def session_id_for(name: str | None, counter: int) -> str:
    """A file-name-safe, unique id: date-time, a counter, and the header's session name if any."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    clean = _NAME.sub("_", name or "").strip("._")[:40]
    return f"{stamp}-{counter:03d}" + (f"-{clean}" if clean else "")


class _PeerClosed(Exception):
    pass


async def _read_header(reader: asyncio.StreamReader, decoder: StreamDecoder, read_size: int) -> HeaderReceived:
    while True:
        event = decoder.next_event()
        if isinstance(event, HeaderReceived):
            return event
        if isinstance(event, StreamEnded):
            raise _PeerClosed(f"peer closed before a complete header ({event.truncated_bytes} bytes)")
        chunk = await reader.read(read_size)
        decoder.receive_data(chunk)


DRAIN_WAIT = 0.1  # s: at shutdown, a peer that sends nothing for this long is done
DRAIN_LIMIT = 1.0  # s: and a peer that keeps sending gets this long after the stop, no more


async def _read_or_stop(reader: asyncio.StreamReader, config: SessionConfig, stopping: asyncio.Event,
                        drain: list) -> bytes | None:
    """The next chunk (b"" at end of stream), or None on idle timeout or, once the server is
    stopping, when the bytes already on their way are in (see DRAIN_WAIT / DRAIN_LIMIT).
    ``drain`` holds the drain deadline once the stop has been seen."""
    loop = asyncio.get_running_loop()
    if not stopping.is_set():
        read = asyncio.ensure_future(reader.read(config.read_size))
        stop = asyncio.ensure_future(stopping.wait())
        try:
            done, _ = await asyncio.wait({read, stop}, timeout=config.idle_timeout,
                                         return_when=asyncio.FIRST_COMPLETED)
        finally:
            stop.cancel()
        if read in done:
            return read.result()
        if stop not in done:
            read.cancel()
            return None
    else:
        read = asyncio.ensure_future(reader.read(config.read_size))
    if not drain:
        drain.append(loop.time() + DRAIN_LIMIT)
    wait = min(DRAIN_WAIT, drain[0] - loop.time())
    try:
        if wait <= 0:
            raise asyncio.TimeoutError
        return await asyncio.wait_for(read, wait)
    except (TimeoutError, asyncio.TimeoutError):
        read.cancel()
        return None


async def run_session(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, config: SessionConfig,
                      fingerprint: bytes, counter: int, animator: FaceAnimator,
                      preview: PreviewHub | None = None, busy: bool = False,
                      on_result=None, stopping: asyncio.Event | None = None) -> SessionResult | None:
    """Serve one connection to its end; returns what happened (None if it never got past the header).

    When ``stopping`` is set (the server shuts down) the session waits for no new bytes: it
    renders what has already arrived (a pause of ``DRAIN_WAIT``, or ``DRAIN_LIMIT`` after the
    stop, ends it), then closes its outputs.
    """
    stopping = stopping or asyncio.Event()
    peer = "%s:%s" % (writer.get_extra_info("peername") or ("?", "?"))[:2]
    decoder = StreamDecoder()
    decode_timer = StageTimer()
    try:
        try:
            header_event = await asyncio.wait_for(_read_header(reader, decoder, config.read_size),
                                                  config.handshake_timeout)
        except RemoteProtocolError as exc:
            reject = reject_for(exc)
            log.warning("%s: bad header, rejected: %s", peer, exc)
            writer.write(reject.encode())
            await writer.drain()
            return None
        except (TimeoutError, asyncio.TimeoutError):
            log.warning("%s: no session header within %.1f s; closing", peer, config.handshake_timeout)
            return None
        except (_PeerClosed, ConnectionError) as exc:
            log.info("%s: %s", peer, exc)
            return None
        header = header_event.header
        reply = check_header(header, fingerprint)
        if busy and not isinstance(reply, Reject):
            reply = Reject(RejectCode.BUSY, "the synthesizer is at its session limit; try again later")
        writer.write(reply.encode())
        await writer.drain()
        if isinstance(reply, Reject):
            log.warning("%s: session rejected (%s): %s", peer, reply.code.name if hasattr(reply.code, "name")
                        else reply.code, reply.reason)
            return None
    except ConnectionError as exc:
        log.info("%s: connection lost during the handshake: %s", peer, exc)
        return None

    sid = session_id_for(header.session_name, counter)
    result = SessionResult(sid, peer)
    slog = logging.LoggerAdapter(log, {"session": sid})
    slog.info("session %s from %s: %.2f fps%s", sid, peer, header.fps,
              f", name {header.session_name!r}" if header.session_name else "")
    worker = RenderWorker(result, config, header.fps, animator, preview)
    pending: deque[Future] = deque()
    try:
        await worker.open()
    except Exception as exc:
        result.ok, result.reason = False, f"could not open outputs: {exc}"
        slog.error("%s: %s", sid, result.reason)
        writer.close()
        try:
            await worker.close()
        except Exception:
            slog.exception("%s: cleaning up after the failed open", sid)
        if on_result is not None:
            on_result(result)
        return result
    cancelled = False
    drain: list = []  # the drain deadline, once the server is stopping
    try:
        while True:
            ended = False
            while True:
                t0 = time.perf_counter()
                event = decoder.next_event()
                if event is NEED_DATA:
                    break
                if isinstance(event, FrameReceived):
                    decode_timer.add("decode", time.perf_counter() - t0)
                    pending.append(worker.submit(event.index, event.frame))
                    while len(pending) >= config.window:
                        await asyncio.wrap_future(pending.popleft())
                elif isinstance(event, StreamEnded):
                    ended = True
                    result.reason = "peer closed the stream" + (
                        f"; {event.truncated_bytes} trailing bytes of an incomplete frame ignored"
                        if event.truncated_bytes else "")
                    break
            if ended:
                break
            chunk = await _read_or_stop(reader, config, stopping, drain)
            if chunk is None:
                if stopping.is_set():
                    result.ok, result.reason = False, "server shut down"
                else:
                    result.ok, result.reason = False, f"idle for {config.idle_timeout:g} s: timed out"
                break
            decoder.receive_data(chunk)
    except RemoteProtocolError as exc:
        result.ok, result.reason = False, f"malformed stream: {exc}"
    except ConnectionError as exc:
        result.ok, result.reason = False, f"peer vanished: {exc.__class__.__name__}"
    except asyncio.CancelledError:
        result.ok, result.reason = False, "server shut down"
        cancelled = True
    except Exception as exc:  # a render or sink failure: end this session, keep the server
        result.ok, result.reason = False, f"internal error: {exc!r}"
        slog.exception("%s: session failed", sid)
    finally:
        writer.close()
        for fut in pending:
            try:
                await asyncio.shield(asyncio.wrap_future(fut))
            except asyncio.CancelledError:
                cancelled = True
                try:
                    fut.result()  # finish the frame already handed over, so the video stays whole
                except Exception as exc:
                    result.ok = False
                    result.reason = result.reason or f"render failed: {exc!r}"
            except Exception as exc:
                result.ok = False
                result.reason = result.reason or f"render failed: {exc!r}"
        try:
            await asyncio.shield(worker.close())
        except asyncio.CancelledError:
            cancelled = True
        except Exception as exc:  # e.g. the render process died: report it, keep the server
            result.ok = False
            result.reason = result.reason or f"closing the outputs failed: {exc!r}"
            slog.error("%s: closing the outputs failed: %r", sid, exc)
        result.timer.merge(decode_timer)
        if on_result is not None:
            on_result(result)
        (slog.info if result.ok else slog.warning)(
            "session %s ended after %d frames: %s", sid, result.frames, result.reason)
    if cancelled:
        raise asyncio.CancelledError
    return result
