"""One broker session as the byte stream and writer a `synthesizer.session.LiveSession` reads and answers.

`SubjectReader.read` gives the announced header first, then the frames of the session's subject
as they come, then ``b""`` at the analyzer's end message: what a TCP connection gives.  A broker
does not slow its publisher down when a subscriber is behind, so the reader holds at most
``backlog_frames`` frames and drops the oldest beyond that (as the analyzer's TCP client does when
the network is behind); frames missing between batches — dropped here or by the broker — are
counted in ``lost``.  While nothing arrives for ``quiet_s`` it asks whether the analyzer is still
there (``check_peer``): one that is gone ends the session at once as a vanished peer, as a reset
TCP connection would, instead of after the idle timeout.

`ReplyWriter` sends the session's one reply (Accept or Reject) as the answer to its announcement.
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from collections.abc import Awaitable, Callable

from protocol.broker import EndMessage, FramesMessage, HeaderMessage, parse_session_message
from protocol.errors import RemoteProtocolError

log = logging.getLogger(__name__)

BACKLOG_FRAMES = 64  # frames held while the renderer is behind (about 2 s at 30 fps); the oldest go first
QUIET_S = 1.0  # seconds without a message before the analyzer is asked whether it is still there


class SubjectReader:
    """The session's bytes, in order: ``deliver`` each message of its subject, ``read`` like a socket."""

    def __init__(self, header_raw: bytes, frame_bytes: int, check_peer: Callable[[], Awaitable[bool]], *,
                 backlog_frames: int = BACKLOG_FRAMES, quiet_s: float = QUIET_S):
        self.header_raw, self.frame_bytes = bytes(header_raw), frame_bytes
        self.check_peer, self.backlog_frames, self.quiet_s = check_peer, backlog_frames, quiet_s
        self.received = 0  # frames delivered by the broker
        self.lost = 0  # frames that never reached the session (dropped here, or by the broker)
        self._header_pending = True
        self._batches: deque[FramesMessage] = deque()
        self._queued = 0
        self._next_index = 0
        self._eof = False
        self._failure: Exception | None = None
        self._arrived = asyncio.Event()

    # ---- the subscription's side ------------------------------------------------------
    def deliver(self, payload: bytes) -> None:
        """One message of the session's subject (called in order, never blocks)."""
        if self._eof or self._failure is not None:
            return
        try:
            message = parse_session_message(payload, self.frame_bytes)
        except RemoteProtocolError as exc:
            self.fail(exc)
            return
        if isinstance(message, HeaderMessage):
            if message.raw != self.header_raw:  # the subject repeats the announced header, nothing else
                self.fail(RemoteProtocolError(0, "the session's subject carries another header than its announcement"))
            return
        if isinstance(message, EndMessage):
            self._eof = True
        else:
            self.received += message.count
            self._batches.append(message)
            self._queued += message.count
            while self._queued > self.backlog_frames and len(self._batches) > 1:
                self._queued -= self._batches.popleft().count  # counted as lost when the next is read
        self._arrived.set()

    def fail(self, exc: Exception) -> None:
        """End the stream with ``exc`` (raised by the next ``read``): bad bytes, or the broker lost."""
        if self._failure is None and not self._eof:
            self._failure = exc
            self._arrived.set()

    # ---- the session's side -----------------------------------------------------------
    async def read(self, n: int = -1) -> bytes:
        """The next bytes of the stream (the header, then whole frames), ``b""`` at its end."""
        if self._header_pending:
            self._header_pending = False
            return self.header_raw
        while True:
            while self._batches:
                data = self._take()
                if data:
                    return data
            if self._failure is not None:
                raise self._failure
            if self._eof:
                return b""
            self._arrived.clear()
            try:
                await asyncio.wait_for(self._arrived.wait(), self.quiet_s)
            except asyncio.TimeoutError:
                if not await self.check_peer():
                    self.fail(ConnectionResetError("the analyzer is gone (nobody answers for the session on the broker)"))

    def _take(self) -> bytes:
        """The next batch's frames not yet passed (empty if it holds none), counting any gap before it."""
        batch = self._batches.popleft()
        self._queued -= batch.count
        data, first = batch.data, batch.first
        if first < self._next_index:  # frames already passed (one publisher never repeats them): skip
            skip = min(self._next_index - first, batch.count)
            data, first = data[skip * self.frame_bytes:], first + skip
        if not data:
            return data
        if first > self._next_index:
            self.lost += first - self._next_index
            log.warning("%d frames lost before frame %d (the renderer fell behind, or the broker dropped them)",
                        first - self._next_index, first)
        self._next_index = first + len(data) // self.frame_bytes
        return data


class ReplyWriter:
    """The writer side of a broker session: the reply goes back as the answer to its announcement;
    ``close`` releases the session's subscriptions (``on_close``, once)."""

    def __init__(self, respond: Callable[[bytes], Awaitable[None]], peer: tuple[str, str],
                 on_close: Callable[[], None]):
        self._respond, self.peer, self._on_close = respond, peer, on_close
        self._out = bytearray()
        self._replied = False
        self._closed = False

    def write(self, data: bytes) -> None:
        if not self._replied:
            self._out += data

    async def drain(self) -> None:
        if self._out and not self._replied:
            self._replied = True  # a session has one reply; anything after it has no one to go to
            reply, self._out = bytes(self._out), bytearray()
            try:
                await self._respond(reply)
            except Exception as exc:  # noqa: BLE001 -- nats-py's errors: the broker went away
                raise ConnectionResetError(f"cannot answer through the broker: {exc}") from None

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._on_close()

    def is_closing(self) -> bool:
        return self._closed

    def get_extra_info(self, name: str, default=None):
        return self.peer if name == "peername" else default
