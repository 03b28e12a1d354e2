"""The session header (analyzer -> synthesizer, once, before the first frame).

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
version policy lives in `protocol.reply.check_header`, not in the parser.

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
and readers from before the layer refuse any flag (`protocol.reply.check_header`).  The field alone
decides how long the frames are (the parser accepts any layout id and k in 1..7, so a
stream can be framed without knowing its layout); whether the flag, the field and the
layout agree is `check_header`'s call, not the parser's.

The synthesizer's answer to a header, and the verdict that picks it (`check_header`), are
`protocol.reply`.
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
from .residual import MAX_RESIDUAL_BYTES

__all__ = [
    "HEADER_MAGIC", "PROTOCOL_VERSION", "SUPPORTED_VERSIONS", "HEADER_FIXED_SIZE", "MAX_OPTIONAL_BLOCK",
    "MAX_HEADER_SIZE", "FieldType", "SessionHeader", "parse_header", "FLAG_RESIDUAL", "KNOWN_FLAGS",
]

HEADER_MAGIC = b"9BYT"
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
KNOWN_FLAGS = FLAG_RESIDUAL  # the flags this version defines
FINGERPRINT_SIZE = 32
_MAX_CENTI_FPS = 0xFFFF


class FieldType(enum.IntEnum):
    """Known optional header fields (TLV types)."""

    SESSION_NAME = 1
    SOURCE = 2
    FRAME_SIZE = 3
    RESIDUAL = 4
    TOKEN = 5


_KNOWN_TYPES = frozenset(int(t) for t in FieldType)


def magic_mismatch(data: bytes | bytearray | memoryview, start: int, magic: bytes) -> bool:
    """True as soon as the bytes present at ``start`` cannot begin with ``magic``."""
    seen = bytes(data[start:start + len(magic)])
    return seen != magic[:len(seen)]


def parse_exactly(parse, data: bytes | bytearray | memoryview, what: str):
    """``parse(data)``'s message, which must take all of ``data``: incomplete or trailing
    bytes are `RemoteProtocolError` (shared by `SessionHeader.decode` and `reply.decode_reply`)."""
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
        return parse_exactly(parse_header, data, "header")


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
    if magic_mismatch(data, start, HEADER_MAGIC):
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
