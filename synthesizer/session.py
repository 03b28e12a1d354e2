"""One live session: a connection's bytes -> decoder events -> a render thread -> sinks.

The asyncio side only reads the socket, feeds `protocol.decoder.StreamDecoder`, answers
the header and hands frames to the session's `RenderWorker`; it never renders.  The
worker is one thread that owns the session's GL context (`FrameRenderer`) and its sinks,
so frames are drawn and written in order.  At most ``window`` frames are in flight:
when the worker falls behind the session stops reading the socket (TCP backpressure
slows the sender) — the video keeps every frame, none is dropped.

Every way a session can end — the peer closes, sends garbage, stalls, vanishes, or the
server shuts down — goes through one ``finally`` that waits for the frames in flight
and closes the sinks, so the MP4 is always playable.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from protocol.decoder import NEED_DATA, FrameReceived, HeaderReceived, StreamDecoder, StreamEnded
from protocol.errors import RemoteProtocolError
from protocol.header import Reject, RejectCode, check_header, reject_for

from .pipeline import FaceAnimator, FrameRenderer, StageTimer
from .sinks import FapCsvSink, Mp4Sink, PngSink, PreviewHub, PreviewSink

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
    window: int = 8  # frames in flight between the socket and the render thread
    read_size: int = 1 << 16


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


def draw_frame(renderer: FrameRenderer, sinks: list, index: int, frame, result: SessionResult) -> None:
    """The per-frame path every output shares (live sessions and replay): render, then every sink."""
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


class RenderWorker:
    """A session's render thread: its GL context, pipeline and sinks live and die in it."""

    def __init__(self, result: SessionResult, config: SessionConfig, fps: float, animator: FaceAnimator,
                 preview: PreviewHub | None = None):
        self.result, self.config, self.fps, self.animator, self.preview = result, config, fps, animator, preview
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"render-{result.session_id}")
        self._renderer: FrameRenderer | None = None
        self._sinks: list = []

    # -- run in the worker thread ---------------------------------------------------------
    def _open(self) -> None:
        cfg, sid = self.config, self.result.session_id
        self._renderer = FrameRenderer(cfg.width, cfg.height, channel_order="bgr", antialias=cfg.antialias,
                                       animator=self.animator, timer=self.result.timer)
        try:
            self.result.mp4 = cfg.out_dir / f"{sid}.mp4"
            self.result.csv = cfg.out_dir / f"{sid}.faps.csv"
            self._sinks.append(Mp4Sink(self.result.mp4, self.fps, (cfg.width, cfg.height)))
            self._sinks.append(FapCsvSink(self.result.csv, self.animator.synthesizer.amplitudes))
            if cfg.frames_dir is not None:
                self._sinks.append(PngSink(cfg.frames_dir / sid))
            if self.preview is not None:
                self._sinks.append(PreviewSink(self.preview, sid))
        except Exception:
            self._close()
            raise

    def _render(self, index: int, frame) -> None:
        draw_frame(self._renderer, self._sinks, index, frame, self.result)  # type: ignore[arg-type]

    def _close(self) -> None:
        for sink in self._sinks:
            try:
                sink.close()
            except Exception:
                log.exception("%s: closing %s failed", self.result.session_id, type(sink).__name__)
        self._sinks = []
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- called from the event loop ---------------------------------------------------------
    async def open(self) -> None:
        await asyncio.wrap_future(self._executor.submit(self._open))

    def submit(self, index: int, frame) -> Future:
        return self._executor.submit(self._render, index, frame)

    async def close(self) -> None:
        try:
            await asyncio.wrap_future(self._executor.submit(self._close))
        finally:
            self._executor.shutdown(wait=False)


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


async def run_session(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, config: SessionConfig,
                      fingerprint: bytes, counter: int, animator: FaceAnimator,
                      preview: PreviewHub | None = None, busy: bool = False,
                      on_result=None) -> SessionResult | None:
    """Serve one connection to its end; returns what happened (None if it never got past the header)."""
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
        await worker.close()
        if on_result is not None:
            on_result(result)
        return result
    cancelled = False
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
            try:
                chunk = await asyncio.wait_for(reader.read(config.read_size), config.idle_timeout)
            except (TimeoutError, asyncio.TimeoutError):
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
                fut.result()  # finish the frame already handed over, so the video stays whole
            except Exception as exc:
                result.ok = False
                result.reason = result.reason or f"render failed: {exc!r}"
        try:
            await asyncio.shield(worker.close())
        except asyncio.CancelledError:
            cancelled = True
        result.timer.merge(decode_timer)
        if on_result is not None:
            on_result(result)
        (slog.info if result.ok else slog.warning)(
            "session %s ended after %d frames: %s", sid, result.frames, result.reason)
    if cancelled:
        raise asyncio.CancelledError
    return result
