"""Stream decoders: bytes in, events out (h11 style).

No I/O.  The caller owns the socket or file: it hands every chunk it reads to
``receive_data`` (``b""`` once, at end of stream) and pulls events with
``next_event`` until `NEED_DATA`::

    decoder = StreamDecoder()
    decoder.receive_data(chunk)
    while (event := decoder.next_event()) is not NEED_DATA:
        ...  # HeaderReceived, then FrameReceived per frame, finally StreamEnded

Events depend only on the bytes, never on how they were split into chunks.
Bad bytes raise `RemoteProtocolError` (offset, reason); the decoder then stays
broken and every later call raises the same error.  The end of the stream is an
event, `StreamEnded`, whose ``truncated_bytes`` counts the bytes of an
incomplete header or frame left at the end (not an exception: a recording cut
by a crash keeps its whole frames).

Memory is bounded: unparsed bytes live in one bytearray that is compacted when
new data arrives, so a partial event never holds more than one header
(`header.MAX_HEADER_SIZE`) or frame, and ``max_buffer`` caps what a caller may
feed without draining events.

Which decoder for which direction:
* `StreamDecoder` (synthesizer side, recordings): session header, then frames.
* `ReplyDecoder` (analyzer side): the synthesizer's one `Accept` / `Reject`.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from .errors import LocalProtocolError, RemoteProtocolError
from .frame import Frame, decode_frame
from .header import MAX_HEADER_SIZE, SessionHeader, parse_header
from .reply import MAX_REPLY_SIZE, Accept, Reject, parse_reply

__all__ = [
    "NEED_DATA", "HeaderReceived", "FrameReceived", "StreamEnded", "StreamEvent", "ReplyEvent",
    "StreamDecoder", "ReplyDecoder", "iter_events", "DEFAULT_MAX_BUFFER",
]

DEFAULT_MAX_BUFFER = 1 << 20


class _Sentinel(enum.Enum):
    NEED_DATA = "NEED_DATA"

    def __repr__(self) -> str:
        return self.value


#: Returned by ``next_event`` when no event can be built from the bytes so far.
NEED_DATA = _Sentinel.NEED_DATA


@dataclass(frozen=True)
class HeaderReceived:
    """The session header; ``raw`` is its exact bytes (what a recording stores)."""

    header: SessionHeader
    raw: bytes


@dataclass(frozen=True)
class FrameReceived:
    """Frame number ``index`` (0-based) and its wire bytes (9, or 9 + k with the residual layer)."""

    frame: Frame
    index: int
    raw: bytes


@dataclass(frozen=True)
class StreamEnded:
    """End of stream; ``truncated_bytes`` > 0 when it stopped inside a header/frame/reply."""

    truncated_bytes: int = 0


StreamEvent = HeaderReceived | FrameReceived | StreamEnded
ReplyEvent = Accept | Reject | StreamEnded


class _State(enum.Enum):
    EXPECT_HEADER = "expect header"
    EXPECT_FRAMES = "expect frames"
    EXPECT_REPLY = "expect reply"
    REPLY_DONE = "reply done"
    ENDED = "ended"
    ERROR = "error"


class _BufferedDecoder:
    """Buffering, end of stream and the error state; subclasses parse one event."""

    _initial_state: _State

    def __init__(self, max_buffer: int) -> None:
        if max_buffer < self._min_buffer():
            raise LocalProtocolError(f"max_buffer must be at least {self._min_buffer()} bytes, got {max_buffer}")
        self.max_buffer = max_buffer
        self.state = self._initial_state
        self._buf = bytearray()
        self._pos = 0  # read position in _buf
        self._base = 0  # stream offset of _buf[0]
        self._eof = False
        self._error: RemoteProtocolError | None = None
        self._ended: StreamEnded | None = None

    @staticmethod
    def _min_buffer() -> int:
        return MAX_HEADER_SIZE

    @property
    def offset(self) -> int:
        """Stream offset of the first byte not yet turned into an event."""
        return self._base + self._pos

    @property
    def buffered(self) -> int:
        """Bytes received but not yet turned into an event."""
        return len(self._buf) - self._pos

    def receive_data(self, data: bytes | bytearray | memoryview) -> None:
        """Add received bytes; ``b""`` marks the end of the stream."""
        if self._error is not None:
            raise self._error
        if self._eof:
            if data:
                raise LocalProtocolError("receive_data called with data after the end of the stream (b'')")
            return
        if not data:
            self._eof = True
            return
        if self._pos:  # compact: drop what events already consumed (amortised, never quadratic)
            del self._buf[:self._pos]
            self._base += self._pos
            self._pos = 0
        if len(self._buf) + len(data) > self.max_buffer:
            raise LocalProtocolError(
                f"{len(self._buf) + len(data)} bytes would be buffered, more than max_buffer={self.max_buffer}; "
                "drain next_event() before feeding more")
        self._buf += data

    def next_event(self):
        """The next event, or `NEED_DATA`; raises `RemoteProtocolError` on bad bytes."""
        if self._error is not None:
            raise self._error
        if self._ended is not None:
            return self._ended
        try:
            parsed = self._parse_one()
        except RemoteProtocolError as exc:
            self._error = exc
            self.state = _State.ERROR
            raise
        if parsed is not None:
            event, size = parsed
            self._pos += size
            return event
        if self._eof:
            self._ended = StreamEnded(self.buffered)
            self.state = _State.ENDED
            return self._ended
        return NEED_DATA

    def _parse_one(self):  # -> tuple[event, bytes consumed] | None
        raise NotImplementedError


class StreamDecoder(_BufferedDecoder):
    """Decodes the analyzer's stream: one `HeaderReceived`, then `FrameReceived` events.

    The header's structure is checked here (magic, lengths, field values); whether
    its version and model are acceptable is `reply.check_header`'s call.
    """

    _initial_state = _State.EXPECT_HEADER

    def __init__(self, max_buffer: int = DEFAULT_MAX_BUFFER) -> None:
        super().__init__(max_buffer)
        self.header: SessionHeader | None = None
        self.frames_received = 0

    def next_event(self) -> HeaderReceived | FrameReceived | StreamEnded | _Sentinel:
        return super().next_event()

    def _parse_one(self):
        if self.state is _State.EXPECT_HEADER:
            parsed = parse_header(self._buf, self._pos, stream_offset=self.offset)
            if parsed is None:
                return None
            header, end = parsed
            self.header = header
            self.state = _State.EXPECT_FRAMES
            return HeaderReceived(header, bytes(self._buf[self._pos:end])), end - self._pos
        size = self.header.frame_bytes  # type: ignore[union-attr]
        if self.buffered < size:
            return None
        raw = bytes(self._buf[self._pos:self._pos + size])
        frame = decode_frame(raw, stream_offset=self.offset, residual=self.header.residual)  # type: ignore[union-attr]
        index = self.frames_received
        self.frames_received += 1
        return FrameReceived(frame, index, raw), size


class ReplyDecoder(_BufferedDecoder):
    """Decodes the synthesizer's reply: one `Accept` or `Reject`, then only the end of stream.

    Bytes after the reply are a `RemoteProtocolError` (version 1 sends nothing else).
    """

    _initial_state = _State.EXPECT_REPLY

    def __init__(self, max_buffer: int = DEFAULT_MAX_BUFFER) -> None:
        super().__init__(max_buffer)
        self.reply: Accept | Reject | None = None

    @staticmethod
    def _min_buffer() -> int:
        return MAX_REPLY_SIZE

    def next_event(self) -> Accept | Reject | StreamEnded | _Sentinel:
        return super().next_event()

    def _parse_one(self):
        if self.state is _State.REPLY_DONE:
            if self.buffered:
                # No count of the bytes: how many have arrived depends on the chunking, the verdict must not.
                raise RemoteProtocolError(self.offset, "bytes after the reply (the synthesizer sends nothing else)")
            return None
        parsed = parse_reply(self._buf, self._pos, stream_offset=self.offset)
        if parsed is None:
            return None
        reply, end = parsed
        self.reply = reply
        self.state = _State.REPLY_DONE
        return reply, end - self._pos


def iter_events(chunks: Iterable[bytes], decoder: StreamDecoder | ReplyDecoder | None = None) -> Iterator:
    """Every event of a chunked stream, ending with its `StreamEnded`.

    Empty chunks are skipped (the iterable's end is the end of the stream).
    Raises `RemoteProtocolError` at the first bad byte, after yielding every event
    before it.
    """
    decoder = StreamDecoder() if decoder is None else decoder
    for chunk in chunks:
        if not chunk:
            continue
        decoder.receive_data(chunk)
        while (event := decoder.next_event()) is not NEED_DATA:
            yield event
    decoder.receive_data(b"")
    while True:
        event = decoder.next_event()
        yield event
        if isinstance(event, StreamEnded):
            return
