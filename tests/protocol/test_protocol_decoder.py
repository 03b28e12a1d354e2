"""Stream and reply decoders: chunking equivalence, error state, end of stream, fuzzing."""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.decoder import (
    NEED_DATA, FrameReceived, HeaderReceived, ReplyDecoder, StreamDecoder, StreamEnded, iter_events,
)
from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.frame import FRAME_SIZE, encode_frame
from protocol.header import MAX_HEADER_SIZE, SessionHeader
from protocol.reply import Accept, Reject, RejectCode

HEADER = SessionHeader(fps=30, model_fingerprint=bytes(range(32)), session_name="t", frame_size=(64, 48),
                       extra_fields=((77, b"future"),))
HEADER_RAW = HEADER.encode()
FRAMES = [encode_frame([i + 1, 2, 3, 4, 5, 6 * (i % 3)], i - 20, 3 * i, -i) for i in range(40)]
STREAM = HEADER_RAW + b"".join(FRAMES)


def run(decoder, chunks):
    """Feed chunks, drain after each, then end the stream: (events, error or None)."""
    events = []
    try:
        for chunk in chunks:
            decoder.receive_data(chunk)
            while (event := decoder.next_event()) is not NEED_DATA:
                events.append(event)
        decoder.receive_data(b"")
        events.append(decoder.next_event())
        return events, None
    except RemoteProtocolError as exc:
        return events, exc


def split(data, cuts):
    cuts = sorted({c % (len(data) + 1) for c in cuts})
    bounds = [0, *cuts, len(data)]
    return [data[a:b] for a, b in zip(bounds, bounds[1:]) if b > a]


def test_whole_stream_events():
    events, error = run(StreamDecoder(), [STREAM])
    assert error is None
    assert events[0] == HeaderReceived(HEADER, HEADER_RAW)
    frames = events[1:-1]
    assert [e.index for e in frames] == list(range(len(FRAMES)))
    assert [e.raw for e in frames] == FRAMES
    assert all(isinstance(e, FrameReceived) and e.frame.encode() == e.raw for e in frames)
    assert events[-1] == StreamEnded(0)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, len(STREAM)), max_size=30))
def test_any_chunking_gives_identical_events(cuts):
    reference, _ = run(StreamDecoder(), [STREAM])
    events, error = run(StreamDecoder(), split(STREAM, cuts))
    assert error is None and events == reference


# Optional-field blocks as a sender (honest or not) might build them: TLVs of known and unknown
# types whose declared length may be shorter or longer than the value that follows it.
tlv_fields = st.lists(st.tuples(st.sampled_from([1, 2, 3, 4, 5, 200]), st.binary(max_size=12), st.integers(-3, 3)),
                      max_size=5)


def optional_block(fields) -> bytes:
    return b"".join(bytes([kind]) + struct.pack("<H", max(0, len(value) + delta)) + value
                    for kind, value, delta in fields)


def header_with_block(block: bytes) -> bytes:
    return b"9BYT\x01\x00" + struct.pack("<H", 3000) + bytes(32) + struct.pack("<H", len(block)) + block


@settings(max_examples=150, deadline=None)
@given(tlv_fields, st.integers(0, 4), st.lists(st.integers(0, 200), max_size=8))
def test_every_split_of_a_header_with_optional_fields_gives_the_same_events(fields, frames, cuts):
    data = header_with_block(optional_block(fields)) + b"".join(FRAMES[:frames])
    reference = run(StreamDecoder(), [data])
    assert run(StreamDecoder(), split(data, cuts)) == reference
    assert run(StreamDecoder(), [data[i:i + 1] for i in range(len(data))]) == reference


def test_a_field_overrunning_its_block_is_refused_even_with_frames_in_the_same_read():
    # A name declaring 12 bytes in a 5-byte block: the 7 bytes after the block are frame bytes.
    raw = header_with_block(b"\x01\x0c\x00ab")
    for data in (raw, raw + b"".join(FRAMES[:3])):
        events, error = run(StreamDecoder(), [data])
        assert events == [] and error.offset == 42 and "declares 12 bytes, 2 left" in error.reason


def test_byte_at_a_time_equals_all_at_once_and_memory_stays_bounded():
    stream = STREAM + b"".join(FRAMES) * 12  # 4.7 kB: more than the smallest max_buffer
    # The smallest buffer allowed: feeding raises LocalProtocolError if consumed bytes were kept.
    decoder = StreamDecoder(max_buffer=MAX_HEADER_SIZE)
    events = []
    peak = 0
    for i in range(len(stream)):
        decoder.receive_data(stream[i:i + 1])
        peak = max(peak, decoder.buffered)
        while (event := decoder.next_event()) is not NEED_DATA:
            events.append(event)
    decoder.receive_data(b"")
    events.append(decoder.next_event())
    assert events == run(StreamDecoder(), [stream])[0]
    assert peak <= len(HEADER_RAW)  # never more than one header's worth held
    assert decoder.offset == len(stream)


def test_large_feed_is_compacted_on_the_next_feed():
    decoder = StreamDecoder(max_buffer=MAX_HEADER_SIZE)
    fill = STREAM + FRAMES[0] * ((MAX_HEADER_SIZE - 4 - len(STREAM)) // FRAME_SIZE)
    decoder.receive_data(fill + FRAMES[0][:4])  # fills the buffer to within 9 bytes of max_buffer
    while decoder.next_event() is not NEED_DATA:
        pass
    assert decoder.buffered == 4
    # Over max_buffer unless the consumed bytes are dropped first: this feed must be accepted.
    decoder.receive_data(FRAMES[0][4:] + FRAMES[1])
    assert decoder.buffered == 2 * FRAME_SIZE
    assert isinstance(decoder.next_event(), FrameReceived)
    assert isinstance(decoder.next_event(), FrameReceived)


@pytest.mark.parametrize("tail", [1, 5, 8])
def test_truncated_frame_is_an_event_not_an_error(tail):
    events, error = run(StreamDecoder(), [STREAM + FRAMES[0][:tail]])
    assert error is None
    assert events[-1] == StreamEnded(tail)
    assert len(events) == 1 + len(FRAMES) + 1


def test_stream_ending_inside_or_before_the_header():
    assert run(StreamDecoder(), [])[0] == [StreamEnded(0)]
    assert run(StreamDecoder(), [HEADER_RAW[:30]])[0] == [StreamEnded(30)]


def test_bad_magic_is_raised_before_more_bytes_arrive():
    decoder = StreamDecoder()
    decoder.receive_data(b"GET ")
    with pytest.raises(RemoteProtocolError) as info:
        decoder.next_event()
    assert (info.value.offset, info.value.kind) == (0, "bad_magic")


def test_error_state_is_sticky_and_chunking_independent():
    bad = bytearray(STREAM)
    frame7 = len(HEADER_RAW) + 7 * FRAME_SIZE
    bad[frame7] ^= 0x01  # the sum is no longer 255
    bad = bytes(bad)
    events, error = run(StreamDecoder(), [bad])
    assert error is not None and error.offset == frame7
    assert str(error).startswith(f"offset {frame7}: frame bytes sum to ")
    assert [e.index for e in events[1:]] == list(range(7))  # frames before the damage came out
    one_by_one = run(StreamDecoder(), [bad[i:i + 1] for i in range(len(bad))])
    assert one_by_one == (events, error)
    decoder = StreamDecoder()
    decoder.receive_data(bad)
    with pytest.raises(RemoteProtocolError):
        while decoder.next_event() is not NEED_DATA:
            pass
    for call in (decoder.next_event, lambda: decoder.receive_data(b"more"), lambda: decoder.receive_data(b"")):
        with pytest.raises(RemoteProtocolError) as again:
            call()
        assert again.value == error


def test_api_misuse_is_local():
    decoder = StreamDecoder()
    decoder.receive_data(b"")
    decoder.receive_data(b"")  # ending twice is harmless
    with pytest.raises(LocalProtocolError):
        decoder.receive_data(b"late")
    assert decoder.next_event() == decoder.next_event() == StreamEnded(0)
    with pytest.raises(LocalProtocolError):
        StreamDecoder(max_buffer=100)
    small = StreamDecoder(max_buffer=MAX_HEADER_SIZE)
    with pytest.raises(LocalProtocolError, match="max_buffer"):
        small.receive_data(bytes(MAX_HEADER_SIZE + 1))


def test_iter_events():
    events = list(iter_events([STREAM[:10], b"", STREAM[10:]]))
    assert events == run(StreamDecoder(), [STREAM])[0]
    with pytest.raises(RemoteProtocolError):
        list(iter_events([b"nope"]))


# ---------------------------------------------------------------- fuzzing

ALLOWED = (HeaderReceived, FrameReceived, StreamEnded)


def assert_only_protocol_outcomes(data, chunk_size):
    decoder = StreamDecoder()
    steps = 0
    try:
        for start in range(0, len(data), chunk_size):
            decoder.receive_data(data[start:start + chunk_size])
            while (event := decoder.next_event()) is not NEED_DATA:
                assert isinstance(event, ALLOWED)
                steps += 1
                assert steps <= len(data) + 2  # each event consumes bytes: no endless loop
        decoder.receive_data(b"")
        assert isinstance(decoder.next_event(), StreamEnded)
    except RemoteProtocolError as exc:
        assert 0 <= exc.offset <= len(data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400), st.integers(1, 64))
def test_fuzz_random_bytes(data, chunk_size):
    assert_only_protocol_outcomes(data, chunk_size)
    assert_only_protocol_outcomes(b"9BYT" + data, chunk_size)
    assert_only_protocol_outcomes(HEADER_RAW + data, chunk_size)  # garbage where frames belong


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(STREAM) - 1), st.integers(0, 255)), min_size=1, max_size=6),
       st.integers(0, len(STREAM)), st.integers(1, 64))
def test_fuzz_mutated_valid_streams(mutations, cut, chunk_size):
    data = bytearray(STREAM)
    for position, value in mutations:
        data[position] = value
    assert_only_protocol_outcomes(bytes(data[:cut]), chunk_size)
    assert_only_protocol_outcomes(bytes(data), chunk_size)


# ---------------------------------------------------------------- replies

@pytest.mark.parametrize("reply", [Accept(), Reject(RejectCode.MODEL_MISMATCH, "wrong model")])
def test_reply_decoder(reply):
    raw = reply.encode()
    whole = run(ReplyDecoder(), [raw])
    assert whole == ([reply, StreamEnded(0)], None)
    assert run(ReplyDecoder(), [raw[i:i + 1] for i in range(len(raw))]) == whole


def test_reply_decoder_errors_and_truncation():
    events, error = run(ReplyDecoder(), [Accept().encode() + b"x"])
    assert events == [Accept()] and error.offset == 7 and "after the reply" in error.reason
    assert run(ReplyDecoder(), [Reject(RejectCode.BUSY, "full").encode()[:9]]) == ([StreamEnded(9)], None)
    events, error = run(ReplyDecoder(), [b"9BYT\x01"])
    assert events == [] and error.kind == "bad_magic"


@settings(max_examples=100, deadline=None)
@given(st.sampled_from([Accept(), Reject(RejectCode.BUSY, "full")]), st.binary(min_size=1, max_size=8),
       st.lists(st.integers(0, 20), max_size=4))
def test_every_split_of_a_reply_with_bytes_after_it_gives_the_same_verdict(reply, after, cuts):
    data = reply.encode() + after
    reference = run(ReplyDecoder(), [data])
    assert reference[1] is not None and "after the reply" in reference[1].reason
    assert run(ReplyDecoder(), split(data, cuts)) == reference


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=64), st.integers(1, 8))
def test_fuzz_reply_decoder(data, chunk_size):
    for payload in (data, b"9BYR" + data):
        decoder = ReplyDecoder()
        try:
            for start in range(0, len(payload), chunk_size):
                decoder.receive_data(payload[start:start + chunk_size])
                while (event := decoder.next_event()) is not NEED_DATA:
                    assert isinstance(event, (Accept, Reject))
            decoder.receive_data(b"")
            assert isinstance(decoder.next_event(), StreamEnded)
        except RemoteProtocolError:
            pass
