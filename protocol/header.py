"""The session header (analyzer -> synthesizer, once, before the first frame) and
the synthesizer's reply (Accept / Reject).

No I/O; standard library only.  All multi-byte integers are little-endian.

Session header::

    offset size  field
    0      4     magic b"9BYT"
    4      1     version, u8 (this module writes 1)
    5      1     flags, u8 (version 1 defines bit 0, `FLAG_RESIDUAL`; the others are 0)
    6      2     fps in 1/100 frame per second, u16 (3000 = 30.00 fps; 0 is invalid)
    8      32    model fingerprint: sha256 of the coupled expression model, opaque
    40     2     length L of the optional-field block, u16, at most 4096
    42     L     optional fields, each: type u8, length u16, value

Every version keeps this fixed 42-byte prefix and the TLV block; a version may
add flags and field types, never move a field (a different layout would need a
different magic).  That is why any version's header can be parsed here and the
version policy lives in `check_header`, not in the parser.

Optional field types (`FieldType`): 1 session name (utf-8), 2 source
description (utf-8), 3 analysed video frame size (u16 width, u16 height),
4 residual layer (u8 layout, u8 k: every frame is 9 + k bytes, `protocol.residual`),
5 token (the session's shared secret, printable ASCII, `protocol.credentials`; a
recording never holds it).  A
reader keeps the types it does not know, uninterpreted, in
``SessionHeader.extra_fields`` and otherwise skips them, so old readers survive
new fields.  A known type twice, a known type with a bad value, or a field that
overruns the block is malformed.  The block length is checked against its cap
before the block is read, so a hostile length never makes anyone wait for or
hold 64 KiB.

The residual layer changes the frames, so a reader that does not know it must refuse
the session rather than skip the field: a sender sets `FLAG_RESIDUAL` with the field,
and readers from before the layer refuse any flag (`check_header`).  The field alone
decides how long the frames are (the parser accepts any layout id and k in 1..7, so a
stream can be framed without knowing its layout); whether the flag, the field and the
layout agree is `check_header`'s call, not the parser's.

Reply (synthesizer -> analyzer, once)::

    0  4  magic b"9BYR"
    4  1  status, u8: 0 accept, else a `RejectCode`
    5  2  reason length R, u16, at most 1024 (0 for accept)
    7  R  reason, utf-8
"""

from __future__ import annotations

import enum
import math
import numbers
import struct
from dataclasses import dataclass, field, replace

from .credentials import token_problem
from .errors import LocalProtocolError, RemoteProtocolError
from .frame import FRAME_SIZE
from .residual import LAYOUTS, MAX_RESIDUAL_BYTES

__all__ = [
    "HEADER_MAGIC", "REPLY_MAGIC", "PROTOCOL_VERSION", "SUPPORTED_VERSIONS", "HEADER_FIXED_SIZE",
    "MAX_OPTIONAL_BLOCK", "MAX_HEADER_SIZE", "REPLY_FIXED_SIZE", "MAX_REASON_BYTES", "MAX_REPLY_SIZE",
    "FieldType", "SessionHeader", "parse_header", "RejectCode", "Accept", "Reject", "Reply",
    "parse_reply", "decode_reply", "check_header", "reject_for", "FLAG_RESIDUAL",
]

HEADER_MAGIC = b"9BYT"
REPLY_MAGIC = b"9BYR"
PROTOCOL_VERSION = 1
SUPPORTED_VERSIONS: tuple[int, ...] = (1,)
_FIXED = struct.Struct("<4sBBH32sH")
HEADER_FIXED_SIZE = _FIXED.size  # 42
MAX_OPTIONAL_BLOCK = 4096
MAX_HEADER_SIZE = HEADER_FIXED_SIZE + MAX_OPTIONAL_BLOCK
_TLV = struct.Struct("<BH")
_FRAME_SIZE_VALUE = struct.Struct("<HH")
_RESIDUAL_VALUE = struct.Struct("<BB")
FLAG_RESIDUAL = 0x01  # frames carry the residual layer of the RESIDUAL field
_KNOWN_FLAGS = FLAG_RESIDUAL
FINGERPRINT_SIZE = 32
_MAX_CENTI_FPS = 0xFFFF

_REPLY = struct.Struct("<4sBH")
REPLY_FIXED_SIZE = _REPLY.size  # 7
MAX_REASON_BYTES = 1024
MAX_REPLY_SIZE = REPLY_FIXED_SIZE + MAX_REASON_BYTES


class FieldType(enum.IntEnum):
    """Known optional header fields (TLV types)."""

    SESSION_NAME = 1
    SOURCE = 2
    FRAME_SIZE = 3
    RESIDUAL = 4
    TOKEN = 5


_KNOWN_TYPES = frozenset(int(t) for t in FieldType)


def _magic_mismatch(data: bytes | bytearray | memoryview, start: int, magic: bytes) -> bool:
    """True as soon as the bytes present at ``start`` cannot begin with ``magic``."""
    seen = bytes(data[start:start + len(magic)])
    return seen != magic[:len(seen)]


def _parse_exactly(parse, data: bytes | bytearray | memoryview, what: str):
    """``parse(data)``'s message, which must take all of ``data``: incomplete or trailing
    bytes are `RemoteProtocolError` (shared by `SessionHeader.decode` and `decode_reply`)."""
    parsed = parse(data)
    if parsed is None:
        raise RemoteProtocolError(len(data), f"{what} incomplete: {len(data)} bytes")
    message, end = parsed
    if end != len(data):
        raise RemoteProtocolError(end, f"{len(data) - end} bytes after the {what}")
    return message


@dataclass(frozen=True)
class SessionHeader:
    """What the analyzer tells the synthesizer before the first frame.

    fps is kept at the wire's resolution (rounded to 1/100 fps on construction),
    so ``SessionHeader.decode(h.encode()) == h`` always holds.
    residual: (layout, k) of the residual layer, or None for 9-byte frames; a sender
    also sets `FLAG_RESIDUAL` (see `with_residual`).
    """

    fps: float
    model_fingerprint: bytes
    version: int = PROTOCOL_VERSION
    session_name: str | None = None
    source: str | None = None
    frame_size: tuple[int, int] | None = None
    extra_fields: tuple[tuple[int, bytes], ...] = ()
    flags: int = 0
    residual: tuple[int, int] | None = None
    token: str | None = field(default=None, repr=False)  # never printed, never in a recording

    @classmethod
    def with_residual(cls, layout: int, k: int, **fields) -> "SessionHeader":
        """A header for a session with the residual layer: the field and its flag."""
        return cls(residual=(layout, k), flags=fields.pop("flags", 0) | FLAG_RESIDUAL, **fields)

    @property
    def frame_bytes(self) -> int:
        """Bytes of every frame of this session: 9, or 9 + k with the residual layer."""
        return FRAME_SIZE + (self.residual[1] if self.residual else 0)

    def without_token(self) -> "SessionHeader":
        """This header less its credential: what a recording and a log may hold."""
        return replace(self, token=None) if self.token is not None else self

    def __post_init__(self) -> None:
        if not isinstance(self.fps, numbers.Real) or not math.isfinite(self.fps):
            raise LocalProtocolError(f"fps must be a finite number, got {self.fps!r}")
        centi = round(float(self.fps) * 100)
        if not 1 <= centi <= _MAX_CENTI_FPS:
            raise LocalProtocolError(f"fps must be within 0.01..{_MAX_CENTI_FPS / 100}, got {self.fps}")
        object.__setattr__(self, "fps", centi / 100)
        if not isinstance(self.model_fingerprint, (bytes, bytearray, memoryview)):
            raise LocalProtocolError("model_fingerprint must be bytes (a sha256 digest)")
        fingerprint = bytes(self.model_fingerprint)
        if len(fingerprint) != FINGERPRINT_SIZE:
            raise LocalProtocolError(f"model_fingerprint must be {FINGERPRINT_SIZE} bytes, got {len(fingerprint)}")
        object.__setattr__(self, "model_fingerprint", fingerprint)
        for name in ("version", "flags"):
            value = getattr(self, name)
            if not isinstance(value, int) or not 0 <= value <= 255:
                raise LocalProtocolError(f"{name} must be an int in 0..255, got {value!r}")
        for name in ("session_name", "source"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, str):
                raise LocalProtocolError(f"{name} must be a str or None, got {type(value).__name__}")
        if self.token is not None and (problem := token_problem(self.token)) is not None:
            raise LocalProtocolError(problem)
        if self.frame_size is not None:
            size = tuple(self.frame_size)
            if len(size) != 2 or not all(isinstance(v, int) and 1 <= v <= 0xFFFF for v in size):
                raise LocalProtocolError(f"frame_size must be (width, height), each 1..65535, got {self.frame_size!r}")
            object.__setattr__(self, "frame_size", size)
        if self.residual is not None:
            try:
                layout, k = self.residual
            except (TypeError, ValueError):
                raise LocalProtocolError(f"residual must be (layout, k), got {self.residual!r}") from None
            if not (isinstance(layout, int) and 1 <= layout <= 255 and isinstance(k, int)
                    and 1 <= k <= MAX_RESIDUAL_BYTES):
                raise LocalProtocolError(f"residual must be (layout 1..255, k 1..{MAX_RESIDUAL_BYTES}), got {self.residual!r}")
            object.__setattr__(self, "residual", (layout, k))
        extras = []
        for field in self.extra_fields:
            try:
                kind, value = field
            except (TypeError, ValueError):
                raise LocalProtocolError(f"extra_fields holds (type, bytes) pairs, got {field!r}") from None
            if not isinstance(kind, int) or not 0 <= kind <= 255 or kind in _KNOWN_TYPES:
                raise LocalProtocolError(f"extra field type must be an int in 0..255 other than the known {list(map(int, FieldType))}, got {kind!r}")
            if not isinstance(value, (bytes, bytearray, memoryview)):
                raise LocalProtocolError(f"extra field {kind} value must be bytes")
            extras.append((kind, bytes(value)))
        object.__setattr__(self, "extra_fields", tuple(extras))
        block = len(self._optional_block())
        if block > MAX_OPTIONAL_BLOCK:
            raise LocalProtocolError(f"optional fields take {block} bytes, at most {MAX_OPTIONAL_BLOCK} allowed")

    def _optional_block(self) -> bytes:
        fields: list[tuple[int, bytes]] = []
        if self.session_name is not None:
            fields.append((FieldType.SESSION_NAME, self.session_name.encode("utf-8")))
        if self.source is not None:
            fields.append((FieldType.SOURCE, self.source.encode("utf-8")))
        if self.frame_size is not None:
            fields.append((FieldType.FRAME_SIZE, _FRAME_SIZE_VALUE.pack(*self.frame_size)))
        if self.residual is not None:
            fields.append((FieldType.RESIDUAL, _RESIDUAL_VALUE.pack(*self.residual)))
        if self.token is not None:
            fields.append((FieldType.TOKEN, self.token.encode("ascii")))
        fields.extend(self.extra_fields)
        out = bytearray()
        for kind, value in fields:
            if len(value) > 0xFFFF:
                raise LocalProtocolError(f"optional field {int(kind)} is {len(value)} bytes, at most 65535")
            out += _TLV.pack(kind, len(value)) + value
        return bytes(out)

    def encode(self) -> bytes:
        """The header's wire bytes (42 + optional block)."""
        block = self._optional_block()
        return _FIXED.pack(HEADER_MAGIC, self.version, self.flags, round(self.fps * 100),
                           self.model_fingerprint, len(block)) + block

    @classmethod
    def decode(cls, data: bytes | bytearray | memoryview) -> "SessionHeader":
        """Parse exactly one header; incomplete or trailing bytes are `RemoteProtocolError`."""
        return _parse_exactly(parse_header, data, "header")


def parse_header(data: bytes | bytearray | memoryview, start: int = 0, *,
                 stream_offset: int | None = None) -> tuple[SessionHeader, int] | None:
    """Parse a header at ``data[start:]``: ``(header, end index)``, or None if more bytes are needed.

    Raises `RemoteProtocolError` (offsets counted from ``stream_offset``, default
    ``start``) as soon as the bytes present are wrong: bad magic after at most 4
    bytes, an optional block longer than `MAX_OPTIONAL_BLOCK` as soon as its
    length field is in, malformed fields once the block is in.
    """
    base = start if stream_offset is None else stream_offset
    available = len(data) - start
    if _magic_mismatch(data, start, HEADER_MAGIC):
        raise RemoteProtocolError(base, f"bad magic: stream does not start with {HEADER_MAGIC!r}", kind="bad_magic")
    if available < HEADER_FIXED_SIZE:
        return None
    _, version, flags, centi_fps, fingerprint, block_len = _FIXED.unpack_from(data, start)
    if block_len > MAX_OPTIONAL_BLOCK:
        raise RemoteProtocolError(base + 40, f"optional block of {block_len} bytes exceeds the {MAX_OPTIONAL_BLOCK}-byte cap")
    if centi_fps == 0:
        raise RemoteProtocolError(base + 6, "fps is 0")
    if available < HEADER_FIXED_SIZE + block_len:
        return None
    block_start = start + HEADER_FIXED_SIZE
    block_end = block_start + block_len
    # The fields are parsed from a copy of exactly the block (at most 4 KiB): a field can never
    # reach the bytes after it, so the verdict cannot depend on whether frames came in the same read.
    known, extras = _parse_fields(bytes(data[block_start:block_end]), base + HEADER_FIXED_SIZE)
    try:
        header = SessionHeader(
            fps=centi_fps / 100,
            model_fingerprint=fingerprint,
            version=version,
            flags=flags,
            session_name=known.get(FieldType.SESSION_NAME),  # type: ignore[arg-type]
            source=known.get(FieldType.SOURCE),  # type: ignore[arg-type]
            frame_size=known.get(FieldType.FRAME_SIZE),  # type: ignore[arg-type]
            residual=known.get(FieldType.RESIDUAL),  # type: ignore[arg-type]
            token=known.get(FieldType.TOKEN),  # type: ignore[arg-type]
            extra_fields=tuple(extras),
        )
    except LocalProtocolError as exc:  # values the parser let through but the type refuses
        raise RemoteProtocolError(base, f"invalid header: {exc}") from None
    return header, block_end


def _parse_fields(block: bytes, base: int) -> tuple[dict[int, object], list[tuple[int, bytes]]]:
    """The TLV fields of one optional block (``base``: the block's stream offset):
    known types parsed by type, unknown ones kept as ``(type, value)``."""
    known: dict[int, object] = {}
    extras: list[tuple[int, bytes]] = []
    pos = 0
    while pos < len(block):
        where = base + pos
        left = len(block) - pos
        if left < _TLV.size:
            raise RemoteProtocolError(where, f"optional field header needs {_TLV.size} bytes, {left} left in the block")
        kind, length = _TLV.unpack_from(block, pos)
        if length > left - _TLV.size:
            raise RemoteProtocolError(where, f"optional field {kind} declares {length} bytes, "
                                             f"{left - _TLV.size} left in the block")
        value = block[pos + _TLV.size:pos + _TLV.size + length]
        if kind in _KNOWN_TYPES:
            if kind in known:
                raise RemoteProtocolError(where, f"optional field {FieldType(kind).name} appears twice")
            known[kind] = _parse_known_field(FieldType(kind), value, where)
        else:
            extras.append((kind, value))
        pos += _TLV.size + length
    return known, extras


def _parse_known_field(kind: FieldType, value: bytes, where: int) -> object:
    if kind is FieldType.FRAME_SIZE:
        if len(value) != _FRAME_SIZE_VALUE.size:
            raise RemoteProtocolError(where, f"FRAME_SIZE field is {len(value)} bytes, expected {_FRAME_SIZE_VALUE.size}")
        size = _FRAME_SIZE_VALUE.unpack(value)
        if 0 in size:
            raise RemoteProtocolError(where, f"FRAME_SIZE {size[0]}x{size[1]} has a zero side")
        return size
    if kind is FieldType.RESIDUAL:
        if len(value) != _RESIDUAL_VALUE.size:
            raise RemoteProtocolError(where, f"RESIDUAL field is {len(value)} bytes, expected {_RESIDUAL_VALUE.size}")
        layout, k = _RESIDUAL_VALUE.unpack(value)
        if layout == 0 or not 1 <= k <= MAX_RESIDUAL_BYTES:
            raise RemoteProtocolError(where, f"RESIDUAL layout {layout} with {k} bytes: layout must be >= 1, "
                                             f"k 1..{MAX_RESIDUAL_BYTES}")
        return layout, k
    try:
        return value.decode("utf-8")
    except UnicodeDecodeError:
        raise RemoteProtocolError(where, f"{kind.name} field is not valid utf-8") from None


# ---------------------------------------------------------------------------- reply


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
    if _magic_mismatch(data, start, REPLY_MAGIC):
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
    return _parse_exactly(parse_reply, data, "reply")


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
        if _magic_mismatch(data, 0, HEADER_MAGIC):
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
    if header.flags & ~_KNOWN_FLAGS:
        return Reject(RejectCode.MALFORMED, f"version {header.version} defines only flag 0x{_KNOWN_FLAGS:02x}, "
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
