"""Session header and reply: layout, TLV skipping, caps, policy (check_header)."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.header import HEADER_FIXED_SIZE, MAX_OPTIONAL_BLOCK, FieldType, SessionHeader, parse_header
from protocol.reply import (
    Accept, Reject, RejectCode, check_header, decode_reply, parse_reply, reject_for,
)

FP = bytes(range(32))

GOLDEN_HEADER = SessionHeader(fps=30.0, model_fingerprint=FP, session_name="demo", source="cam0",
                              frame_size=(640, 480))
GOLDEN_HEADER_HEX = (
    "39425954" "01" "00" "b80b"                       # magic, version 1, flags 0, 3000 centi-fps
    + FP.hex()                                        # model fingerprint
    + "1500"                                          # optional block: 21 bytes
    + "01" "0400" "64656d6f"                          # session name "demo"
    + "02" "0400" "63616d30"                          # source "cam0"
    + "03" "0400" "8002" "e001"                       # frame size 640 x 480
)


def test_golden_header_bytes():
    raw = bytes.fromhex(GOLDEN_HEADER_HEX)
    assert GOLDEN_HEADER.encode() == raw
    assert SessionHeader.decode(raw) == GOLDEN_HEADER
    assert HEADER_FIXED_SIZE == 42


def test_minimal_header_bytes():
    raw = SessionHeader(fps=29.97, model_fingerprint=FP).encode()
    assert raw == bytes.fromhex("3942595401" "00" "b50b") + FP + b"\x00\x00"


texts = st.one_of(st.none(), st.text(max_size=40))
UNKNOWN_TYPES = [t for t in range(256) if t not in set(map(int, FieldType))]
headers = st.builds(
    SessionHeader,
    fps=st.floats(0.01, 655.35),
    model_fingerprint=st.binary(min_size=32, max_size=32),
    version=st.integers(0, 255),
    session_name=texts,
    source=texts,
    frame_size=st.one_of(st.none(), st.tuples(st.integers(1, 65535), st.integers(1, 65535))),
    extra_fields=st.lists(st.tuples(st.sampled_from(UNKNOWN_TYPES), st.binary(max_size=30)), max_size=4).map(tuple),
    flags=st.integers(0, 255),
    residual=st.one_of(st.none(), st.tuples(st.integers(1, 255), st.integers(1, 7))),
    token=st.one_of(st.none(), st.text(st.characters(min_codepoint=0x21, max_codepoint=0x7E), min_size=1,
                                       max_size=40)),
)


@settings(max_examples=200, deadline=None)
@given(headers)
def test_header_round_trip(header):
    raw = header.encode()
    assert SessionHeader.decode(raw) == header
    assert parse_header(raw + b"trailing") == (header, len(raw))
    # Any strict prefix is "need more data", never an error.
    for cut in range(len(raw)):
        assert parse_header(raw[:cut]) is None


def test_fps_is_kept_at_wire_resolution():
    assert SessionHeader(fps=29.971, model_fingerprint=FP).fps == 29.97
    assert SessionHeader(fps=25, model_fingerprint=FP).fps == 25.0


def test_unknown_fields_are_skipped_and_kept():
    # An unknown type 200 (as a newer writer might send) sits between two known fields.
    block = (bytes([1]) + struct.pack("<H", 4) + b"demo"
             + bytes([200]) + struct.pack("<H", 3) + b"\xde\xad\x00"
             + bytes([3]) + struct.pack("<H", 4) + struct.pack("<HH", 320, 240))
    raw = bytes.fromhex("3942595401" "00" "b80b") + FP + struct.pack("<H", len(block)) + block
    header = SessionHeader.decode(raw)
    assert header.session_name == "demo"
    assert header.frame_size == (320, 240)
    assert header.extra_fields == ((200, b"\xde\xad\x00"),)
    assert header.source is None


def test_declared_block_over_the_cap_is_rejected_before_it_arrives():
    raw = bytes.fromhex("3942595401" "00" "b80b") + FP + struct.pack("<H", MAX_OPTIONAL_BLOCK + 1)
    with pytest.raises(RemoteProtocolError) as info:
        parse_header(raw)  # only the 42 fixed bytes are there
    assert info.value.offset == 40
    assert "4097" in info.value.reason


@pytest.mark.parametrize("prefix", [b"G", b"9BX", b"GET ", b"\x00\x00\x00\x00"])
def test_bad_magic_is_reported_at_offset_0_from_the_first_bytes(prefix):
    with pytest.raises(RemoteProtocolError) as info:
        parse_header(prefix)
    assert (info.value.offset, info.value.kind) == (0, "bad_magic")
    assert check_header(prefix, FP) == Reject(RejectCode.BAD_MAGIC, check_header(prefix, FP).reason)
    assert check_header(prefix, FP).code is RejectCode.BAD_MAGIC


def _fixed(block: bytes, fps: int = 3000) -> bytes:
    return b"9BYT\x01\x00" + struct.pack("<H", fps) + FP + struct.pack("<H", len(block)) + block


@pytest.mark.parametrize("raw, offset, words", [
    (_fixed(b"", fps=0), 6, "fps"),
    (_fixed(b"\x01\x04\x00de"), 42, "declares 4 bytes"),  # field overruns the block
    (_fixed(b"\x01\x00"), 42, "needs 3 bytes"),  # truncated field header
    (_fixed(b"\x01\x01\x00a\x01\x01\x00b"), 46, "twice"),
    (_fixed(b"\x02\x02\x00\xff\xfe"), 42, "utf-8"),
    (_fixed(b"\x03\x02\x00\x01\x02"), 42, "FRAME_SIZE"),
    (_fixed(b"\x03\x04\x00\x00\x00\x10\x00"), 42, "zero"),
])
def test_malformed_headers(raw, offset, words):
    with pytest.raises(RemoteProtocolError) as info:
        SessionHeader.decode(raw)
    assert info.value.offset == offset and words in info.value.reason
    reply = check_header(raw, FP)
    assert reply.code is RejectCode.MALFORMED and words in reply.reason


def test_decode_wants_exactly_one_header():
    raw = GOLDEN_HEADER.encode()
    with pytest.raises(RemoteProtocolError, match="after the header"):
        SessionHeader.decode(raw + b"x")
    with pytest.raises(RemoteProtocolError, match="incomplete"):
        SessionHeader.decode(raw[:-1])


@pytest.mark.parametrize("kwargs", [
    dict(fps=0, model_fingerprint=FP),
    dict(fps=float("nan"), model_fingerprint=FP),
    dict(fps=700, model_fingerprint=FP),
    dict(fps=30, model_fingerprint=FP[:31]),
    dict(fps=30, model_fingerprint="not bytes"),
    dict(fps=30, model_fingerprint=FP, version=256),
    dict(fps=30, model_fingerprint=FP, frame_size=(0, 10)),
    dict(fps=30, model_fingerprint=FP, frame_size=(10,)),
    dict(fps=30, model_fingerprint=FP, session_name=b"bytes"),
    dict(fps=30, model_fingerprint=FP, extra_fields=((1, b"known type"),)),
    dict(fps=30, model_fingerprint=FP, extra_fields=((300, b""),)),
    dict(fps=30, model_fingerprint=FP, session_name="x" * (MAX_OPTIONAL_BLOCK - 2)),  # block over the cap
])
def test_bad_headers_are_local_errors(kwargs):
    with pytest.raises(LocalProtocolError):
        SessionHeader(**kwargs)


def test_check_header_verdicts():
    good = GOLDEN_HEADER
    assert check_header(good, FP) == Accept()
    assert check_header(good.encode(), FP) == Accept()
    mismatch = check_header(good, bytes(32))
    assert mismatch.code is RejectCode.MODEL_MISMATCH and FP.hex()[:12] in mismatch.reason
    v2 = SessionHeader(fps=30, model_fingerprint=FP, version=2)
    assert check_header(v2, FP).code is RejectCode.UNKNOWN_VERSION
    assert check_header(v2, FP, supported_versions=(1, 2)) == Accept()
    # A newer peer's header whose rest no longer parses still hears "unknown version".
    assert check_header(b"9BYT\x07garbage", FP).code is RejectCode.UNKNOWN_VERSION
    flagged = SessionHeader(fps=30, model_fingerprint=FP, flags=1)
    assert check_header(flagged, FP).code is RejectCode.MALFORMED
    truncated = check_header(good.encode()[:20], FP)
    assert truncated.code is RejectCode.MALFORMED and "incomplete" in truncated.reason


def test_reject_for_maps_error_kinds():
    assert reject_for(RemoteProtocolError(0, "x", kind="bad_magic")).code is RejectCode.BAD_MAGIC
    assert reject_for(RemoteProtocolError(9, "x")).code is RejectCode.MALFORMED
    long = reject_for(RemoteProtocolError(9, "é" * 2000))
    assert len(long.reason.encode()) <= 1024


# ------------------------------------------------------------------ reply codec

REPLY_CASES = [
    (Accept(), "3942595200" "0000"),
    (Reject(RejectCode.MODEL_MISMATCH, "no"), "3942595203" "0200" "6e6f"),
    (Reject(RejectCode.BUSY), "3942595205" "0000"),
    (Reject(RejectCode.BAD_MAGIC, "é"), "3942595201" "0200" "c3a9"),
]


@pytest.mark.parametrize("reply, hexbytes", REPLY_CASES)
def test_reply_codec(reply, hexbytes):
    raw = bytes.fromhex(hexbytes)
    assert reply.encode() == raw
    assert decode_reply(raw) == reply
    for cut in range(len(raw)):
        assert parse_reply(raw[:cut]) is None


def test_unknown_reject_status_from_a_newer_peer_is_still_a_reject():
    reply = decode_reply(bytes.fromhex("39425952" "2a" "0000"))
    assert isinstance(reply, Reject) and reply.code == 42


@pytest.mark.parametrize("raw, words", [
    (bytes.fromhex("39425952" "00" "0100" "78"), "accept carries"),
    (bytes.fromhex("39425952" "03" "0104"), "cap"),  # 1025-byte reason
    (bytes.fromhex("39425952" "03" "0100" "ff"), "utf-8"),
    (b"HTTP/1.1", "bad magic"),
])
def test_bad_replies(raw, words):
    with pytest.raises(RemoteProtocolError, match=words):
        decode_reply(raw)


def test_reject_validates_itself():
    with pytest.raises(LocalProtocolError):
        Reject(0, "zero is accept")
    with pytest.raises(LocalProtocolError):
        Reject(RejectCode.BUSY, "x" * 1025)
    assert len(Reject.truncating(RejectCode.BUSY, "ü" * 1000).reason.encode()) <= 1024
