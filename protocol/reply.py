"""The synthesizer's reply to a session header (Accept / Reject), and the verdict that picks it.

No I/O; standard library only.  All multi-byte integers are little-endian.

Reply (synthesizer -> analyzer, once, after the header of `protocol.header`)::

    0  4  magic b"9BYR"
    4  1  status, u8: 0 accept, else a `RejectCode`
    5  2  reason length R, u16, at most 1024 (0 for accept)
    7  R  reason, utf-8

`check_header` is the protocol's verdict on a header (version, flags, residual layout, model);
a server adds its own policy around it (credentials first, its session limit last:
`synthesizer.handshake`).

Deadlines: a server answers within `ANSWER_WITHIN_S` of reading a header (a Reject if it cannot
accept by then, e.g. its outputs are not open yet: OUTPUT_UNAVAILABLE), and a client waits
`REPLY_TIMEOUT_S` for the reply, that and a margin: so a client never gives up on a session that
its server then accepts.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

from .errors import LocalProtocolError, RemoteProtocolError
from .header import (
    FLAG_RESIDUAL, HEADER_MAGIC, KNOWN_FLAGS, SUPPORTED_VERSIONS, SessionHeader, magic_mismatch, parse_exactly,
)
from .residual import LAYOUTS

__all__ = [
    "REPLY_MAGIC", "REPLY_FIXED_SIZE", "MAX_REASON_BYTES", "MAX_REPLY_SIZE", "RejectCode", "Accept", "Reject",
    "Reply", "parse_reply", "decode_reply", "check_header", "reject_for", "ANSWER_WITHIN_S", "REPLY_TIMEOUT_S",
]

REPLY_MAGIC = b"9BYR"
_REPLY = struct.Struct("<4sBH")
REPLY_FIXED_SIZE = _REPLY.size  # 7
MAX_REASON_BYTES = 1024
MAX_REPLY_SIZE = REPLY_FIXED_SIZE + MAX_REASON_BYTES
ANSWER_WITHIN_S = 8.0  # s from reading a header to answering it, at most (the server's side)
REPLY_TIMEOUT_S = ANSWER_WITHIN_S + 2.0  # s a client waits for the reply: the server's deadline, and the network's


class RejectCode(enum.IntEnum):
    """Why the synthesizer refuses a session (reply status byte)."""

    BAD_MAGIC = 1
    UNKNOWN_VERSION = 2
    MODEL_MISMATCH = 3
    MALFORMED = 4
    BUSY = 5
    UNSUPPORTED_LAYOUT = 6
    AUTH = 7  # no token, or not the synthesizer's (`protocol.credentials`)
    OUTPUT_UNAVAILABLE = 8  # the synthesizer cannot open the session's outputs (unwritable or full disk)


_REJECT_CODES = frozenset(int(c) for c in RejectCode)


@dataclass(frozen=True)
class Accept:
    """The synthesizer takes the session; frames may follow."""

    def encode(self) -> bytes:
        return _REPLY.pack(REPLY_MAGIC, 0, 0)


@dataclass(frozen=True)
class Reject:
    """The synthesizer refuses the session and closes the connection.

    ``code`` is a `RejectCode` or, from a newer peer, any other status 1..255
    (decoded as a plain int: a reader treats every non-zero status as refusal).
    """

    code: int
    reason: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.code, int) or not 1 <= self.code <= 255:
            raise LocalProtocolError(f"reject code must be an int in 1..255, got {self.code!r}")
        if not isinstance(self.reason, str):
            raise LocalProtocolError("reject reason must be a str")
        size = len(self.reason.encode("utf-8"))
        if size > MAX_REASON_BYTES:
            raise LocalProtocolError(f"reject reason is {size} utf-8 bytes, at most {MAX_REASON_BYTES}")
        if self.code in _REJECT_CODES:
            object.__setattr__(self, "code", RejectCode(self.code))

    @classmethod
    def truncating(cls, code: int, reason: str) -> "Reject":
        """A Reject whose reason is cut (at a character boundary) to fit the 1024-byte cap."""
        raw = reason.encode("utf-8")[:MAX_REASON_BYTES]
        return cls(code, raw.decode("utf-8", errors="ignore"))

    def encode(self) -> bytes:
        reason = self.reason.encode("utf-8")
        return _REPLY.pack(REPLY_MAGIC, int(self.code), len(reason)) + reason


Reply = Accept | Reject


def parse_reply(data: bytes | bytearray | memoryview, start: int = 0, *,
                stream_offset: int | None = None) -> tuple[Reply, int] | None:
    """Parse a reply at ``data[start:]``: ``(reply, end index)``, or None if more bytes are needed.

    Error offsets count from ``stream_offset`` (default ``start``).
    """
    base = start if stream_offset is None else stream_offset
    if magic_mismatch(data, start, REPLY_MAGIC):
        raise RemoteProtocolError(base, f"bad magic: reply does not start with {REPLY_MAGIC!r}", kind="bad_magic")
    if len(data) - start < REPLY_FIXED_SIZE:
        return None
    _, status, length = _REPLY.unpack_from(data, start)
    if length > MAX_REASON_BYTES:
        raise RemoteProtocolError(base + 5, f"reply reason of {length} bytes exceeds the {MAX_REASON_BYTES}-byte cap")
    if status == 0 and length:
        raise RemoteProtocolError(base + 5, f"accept carries a {length}-byte reason; it must carry none")
    end = start + REPLY_FIXED_SIZE + length
    if len(data) < end:
        return None
    if status == 0:
        return Accept(), end
    try:
        reason = bytes(data[start + REPLY_FIXED_SIZE:end]).decode("utf-8")
    except UnicodeDecodeError:
        raise RemoteProtocolError(base + REPLY_FIXED_SIZE, "reply reason is not valid utf-8") from None
    return Reject(status, reason), end


def decode_reply(data: bytes | bytearray | memoryview) -> Reply:
    """Parse exactly one reply; incomplete or trailing bytes are `RemoteProtocolError`."""
    return parse_exactly(parse_reply, data, "reply")


# ---------------------------------------------------------------------------- policy


def reject_for(error: RemoteProtocolError) -> Reject:
    """The reply a synthesizer sends for a header it could not parse."""
    code = RejectCode.BAD_MAGIC if error.kind == "bad_magic" else RejectCode.MALFORMED
    return Reject.truncating(code, str(error))


def check_header(header: SessionHeader | bytes | bytearray | memoryview, expected_fingerprint: bytes,
                 supported_versions: tuple[int, ...] = SUPPORTED_VERSIONS) -> Reply:
    """The synthesizer's verdict on a session header (parsed, or its raw bytes).

    Checks, in this order: magic, version, structure, flags (version 1 defines only
    `FLAG_RESIDUAL`, which must come with a RESIDUAL field and the field with it), the
    residual layout (one `protocol.residual.LAYOUTS` knows, with its k), model
    fingerprint.  Never raises for bad input; returns a `Reject`.
    (BUSY is the server's own decision, not made here.)
    """
    if not isinstance(header, SessionHeader):
        data = bytes(header)
        if magic_mismatch(data, 0, HEADER_MAGIC):
            return Reject(RejectCode.BAD_MAGIC, f"not a ninebyte stream: expected magic {HEADER_MAGIC!r}")
        # The version byte is read before the rest so a newer peer hears "unknown version".
        if len(data) > 4 and data[4] not in supported_versions:
            return Reject(RejectCode.UNKNOWN_VERSION, _version_reason(data[4], supported_versions))
        try:
            header = SessionHeader.decode(data)
        except RemoteProtocolError as exc:
            return reject_for(exc)
    if header.version not in supported_versions:
        return Reject(RejectCode.UNKNOWN_VERSION, _version_reason(header.version, supported_versions))
    if header.flags & ~KNOWN_FLAGS:
        return Reject(RejectCode.MALFORMED, f"version {header.version} defines only flag 0x{KNOWN_FLAGS:02x}, "
                                            f"got 0x{header.flags:02x}")
    if bool(header.flags & FLAG_RESIDUAL) != (header.residual is not None):
        return Reject(RejectCode.MALFORMED, "the residual flag and the RESIDUAL field must come together")
    if header.residual is not None:
        layout, k = header.residual
        if len(LAYOUTS.get(layout, ())) != k:
            known = ", ".join(f"{n} ({len(c)} bytes)" for n, c in LAYOUTS.items())
            return Reject(RejectCode.UNSUPPORTED_LAYOUT, f"residual layout {layout} with {k} bytes is not supported "
                                                         f"(supported: {known})")
    if bytes(header.model_fingerprint) != bytes(expected_fingerprint):
        return Reject(RejectCode.MODEL_MISMATCH,
                      f"model fingerprint {header.model_fingerprint.hex()[:12]}... does not match "
                      f"this synthesizer's {bytes(expected_fingerprint).hex()[:12]}...")
    return Accept()


def _version_reason(version: int, supported: tuple[int, ...]) -> str:
    return f"protocol version {version} not supported (supported: {', '.join(map(str, supported))})"
