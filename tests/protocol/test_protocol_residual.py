"""The residual layer on the wire: channels, golden bytes, the header's negotiation, layered
streams through the decoder (chunking, truncation, fuzz) and recordings."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.decoder import FrameReceived, HeaderReceived, StreamDecoder, StreamEnded
from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.frame import FRAME_SIZE, Frame, decode_frame, encode_frame
from protocol.header import FLAG_RESIDUAL, SessionHeader
from protocol.reply import Accept, Reject, RejectCode, check_header
from protocol.recording import RecordingWriter, read_recording
from protocol.residual import LAYOUTS, MAX_RESIDUAL_BYTES, MISSING, Residual, layout_channels

from test_protocol_decoder import assert_only_protocol_outcomes, run, split

FP = bytes(range(32))
CHANNELS = layout_channels(1)
K = len(CHANNELS)


def test_layout_1_fits_the_budget_and_carries_jaw_lids_and_gaze():
    assert K == 7 and FRAME_SIZE + K <= 16 and MAX_RESIDUAL_BYTES == 7
    faps = [c.faps for c in CHANNELS]
    assert faps[:5] == [(3,), (19,), (20,), (23, 24), (25, 26)]
    assert [c.unit for c in CHANNELS[:5]] == ["MNS", "IRISD", "IRISD", "AU", "AU"]
    assert [c.partner for c in CHANNELS[:5]] == [None, 21, 22, None, None]  # an eye's closure: both lids


def test_an_eye_closure_carries_both_lids_and_gives_back_the_upper_one():
    left = CHANNELS[1]
    assert left.measured({19: 900.0, 21: 100.0}) == 1000.0  # the lids came 1000 IRISD together
    assert left.measured({19: 900.0}) == 900.0 and left.measured({21: 100.0}) is None
    assert left.expected({19: 40.0, 21: 10.0}) == 50.0
    faps = {21: -60.0}  # the receiver's own lower lid
    left.apply(faps, 1000.0)
    assert faps == {21: -60.0, 19: 1060.0}  # the upper lid closes the rest of the way
    gaze = CHANNELS[3]
    assert gaze.measured({23: 1000.0, 24: 3000.0}) == 2000.0 and gaze.measured({24: 3000.0}) == 3000.0
    faps = {}
    gaze.apply(faps, 640.0)
    assert faps == {23: 640.0, 24: 640.0}


GOLDEN_VALUES = [500.0, 1024.0, None, math.radians(10) / 1e-5, -6400.0, 0.0, -4.0]
GOLDEN_RESIDUAL_HEX = "64" "d1" "ff" "9a" "73" "7f" "00"
GOLDEN_FRAME = Frame((0.5, 0.1, 0.1, 0.1, 0.1, 0.1), 12.0, -5.0, 1.0, Residual.from_values(1, GOLDEN_VALUES))
GOLDEN_FRAME_HEX = "7f1a1a1a1919" "11f901" + GOLDEN_RESIDUAL_HEX


def test_golden_residual_and_frame_bytes():
    residual = Residual.from_values(1, GOLDEN_VALUES)
    assert residual.codes.hex() == GOLDEN_RESIDUAL_HEX
    # jaw 500 MNS = code 50 + 50; a shut eye, 1024 IRISD = 81 + 128; 10° of yaw rounds to 27 steps of 640 AU;
    # -12.5 pitch steps round half up to -12; the last component sits at the bottom of its ±4 σ.
    assert residual.values == (500.0, 1024.0, None, 27 * 640.0, -12 * 512.0, 0.0, -4.0)
    raw = bytes.fromhex(GOLDEN_FRAME_HEX)
    assert GOLDEN_FRAME.encode() == raw and len(raw) == 16
    decoded = decode_frame(raw, residual=(1, K))
    assert decoded.residual == residual and decoded.encode() == raw
    assert decode_frame(raw) == decode_frame(raw[:FRAME_SIZE])  # the first 9 bytes are today's frame


def test_values_clamp_to_the_channel_range_and_none_is_missing():
    jaw = CHANNELS[0]
    assert jaw.encode(1e9) == 254 and jaw.decode(254) == jaw.high == 2040.0
    assert jaw.encode(-1e9) == 0 and jaw.decode(0) == jaw.low == -500.0
    assert jaw.encode(None) == MISSING and jaw.decode(MISSING) is None
    for bad in (float("nan"), float("inf"), "3"):
        with pytest.raises(LocalProtocolError):
            jaw.encode(bad)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.none(), st.floats(-1e6, 1e6)), min_size=K, max_size=K))
def test_any_values_round_trip_within_half_a_step_inside_the_range(values):
    decoded = Residual.from_values(1, values).values
    for channel, v, d in zip(CHANNELS, values, decoded):
        if v is None:
            assert d is None
        else:
            assert abs(d - min(channel.high, max(channel.low, v))) <= channel.step / 2 + 1e-9
    assert Residual.from_values(1, decoded).values == decoded  # decoded values re-encode exactly


def test_residual_checks_its_length_and_layout():
    with pytest.raises(LocalProtocolError):
        Residual(1, bytes(6))  # layout 1 is 7 bytes
    with pytest.raises(LocalProtocolError):
        Residual(2, bytes(8))  # no layer is longer than 7
    unknown = Residual(2, bytes(3))  # a later layout can be carried (framed) without being understood
    with pytest.raises(LocalProtocolError, match="layout 2 is not known"):
        unknown.values
    with pytest.raises(LocalProtocolError):
        Residual.from_values(1, [0.0] * 6)
    with pytest.raises(LocalProtocolError):
        Frame((1, 0, 0, 0, 0, 0), 0, 0, 0, residual=b"\x00" * 7)


# ---------------------------------------------------------------- the header

LAYERED = SessionHeader.with_residual(1, K, fps=30.0, model_fingerprint=FP)
LAYERED_HEADER_HEX = ("39425954" "01" "01" "b80b" + FP.hex()  # flags: FLAG_RESIDUAL
                      + "0500" + "04" "0200" "01" "07")        # block: RESIDUAL layout 1, 7 bytes


def test_golden_layered_header_bytes():
    raw = bytes.fromhex(LAYERED_HEADER_HEX)
    assert LAYERED.encode() == raw
    assert SessionHeader.decode(raw) == LAYERED
    assert LAYERED.flags == FLAG_RESIDUAL and LAYERED.residual == (1, K) and LAYERED.frame_bytes == 16
    assert SessionHeader(fps=30.0, model_fingerprint=FP).frame_bytes == 9


def test_check_header_negotiates_the_layer():
    assert check_header(LAYERED, FP) == Accept()
    assert check_header(SessionHeader(fps=30.0, model_fingerprint=FP), FP) == Accept()  # today's session
    cases = {
        "flag without field": SessionHeader(fps=30.0, model_fingerprint=FP, flags=FLAG_RESIDUAL),
        "field without flag": SessionHeader(fps=30.0, model_fingerprint=FP, residual=(1, K)),
        "unknown flag": SessionHeader.with_residual(1, K, fps=30.0, model_fingerprint=FP, flags=0x02),
    }
    for what, header in cases.items():
        reply = check_header(header, FP)
        assert isinstance(reply, Reject) and reply.code == RejectCode.MALFORMED, what
    for layout, k in ((2, 3), (1, 5)):  # a layout this synthesizer does not know, or the wrong size
        reply = check_header(SessionHeader.with_residual(layout, k, fps=30.0, model_fingerprint=FP), FP)
        assert isinstance(reply, Reject) and reply.code == RejectCode.UNSUPPORTED_LAYOUT
        assert f"layout {layout} with {k} bytes" in reply.reason


@pytest.mark.parametrize("value, reason", [(b"\x01", "is 1 bytes"), (b"\x00\x07", "layout must be >= 1"),
                                           (b"\x01\x08", "k 1..7"), (b"\x01\x00", "k 1..7")])
def test_malformed_residual_fields_are_refused_by_the_parser(value, reason):
    block = b"\x04" + len(value).to_bytes(2, "little") + value
    raw = bytes.fromhex("394259540101b80b") + FP + len(block).to_bytes(2, "little") + block
    with pytest.raises(RemoteProtocolError, match=reason):
        SessionHeader.decode(raw)


# ---------------------------------------------------------------- layered streams

FRAMES = [Frame((i + 1, 2, 3, 4, 5, 6 * (i % 3)), i - 20, 3 * i, -i,
                Residual.from_values(1, [40.0 * i, None if i % 7 == 3 else 30.0 * i, 8.0 * i,
                                         -2000.0 * i, 900.0 * i, (i - 20) / 5, None])).encode()
          for i in range(40)]
STREAM = LAYERED.encode() + b"".join(FRAMES)


def test_layered_stream_events():
    events, error = run(StreamDecoder(), [STREAM])
    assert error is None and events[0] == HeaderReceived(LAYERED, LAYERED.encode())
    frames = events[1:-1]
    assert [e.raw for e in frames] == FRAMES and all(len(e.raw) == 16 for e in frames)
    assert all(isinstance(e, FrameReceived) and e.frame.encode() == e.raw for e in frames)
    assert frames[3].frame.residual.values[1] is None and frames[4].frame.residual.values[1] == 120.0
    assert events[-1] == StreamEnded(0)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, len(STREAM)), max_size=30))
def test_any_chunking_of_a_layered_stream_gives_identical_events(cuts):
    assert run(StreamDecoder(), split(STREAM, cuts)) == run(StreamDecoder(), [STREAM])


@pytest.mark.parametrize("tail", [1, 9, 15])
def test_a_layered_stream_cut_inside_a_frame_keeps_every_whole_frame(tail):
    events, error = run(StreamDecoder(), [STREAM + FRAMES[0][:tail]])
    assert error is None and events[-1] == StreamEnded(tail) and len(events) == len(FRAMES) + 2


def test_a_bad_nine_byte_part_is_named_at_its_frame():
    bad = bytearray(STREAM)
    frame5 = len(LAYERED.encode()) + 5 * 16
    bad[frame5 + 2] ^= 0x01
    events, error = run(StreamDecoder(), [bytes(bad)])
    assert error.offset == frame5 and len(events) == 1 + 5


def test_a_header_whose_size_disagrees_with_its_known_layout_fails_on_the_first_frame_as_remote():
    """Found by the fuzzer below (header byte 46, the field's k, set to 1): the header parses (the
    synthesizer rejects it in the negotiation, `check_header`), but a bare decoder then met its
    first frame with a LocalProtocolError."""
    header = SessionHeader.with_residual(1, 1, fps=30.0, model_fingerprint=FP)
    frame = Frame((1, 0, 0, 0, 0, 0), 0.0, 0.0, 0.0).encode() + b"\x32"
    with pytest.raises(RemoteProtocolError, match="layout 1 has 7 bytes, got 1") as err:
        decode_frame(frame, stream_offset=100, residual=header.residual)
    assert err.value.offset == 100 + FRAME_SIZE
    assert_only_protocol_outcomes(header.encode() + frame, 1)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(STREAM) - 1), st.integers(0, 255)), min_size=1, max_size=6),
       st.integers(0, len(STREAM)), st.integers(1, 64))
def test_fuzz_mutated_layered_streams(mutations, cut, chunk_size):
    data = bytearray(STREAM)
    for position, value in mutations:
        data[position] = value
    assert_only_protocol_outcomes(bytes(data[:cut]), chunk_size)
    assert_only_protocol_outcomes(bytes(data), chunk_size)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400), st.integers(1, 64))
def test_fuzz_garbage_after_a_layered_header(data, chunk_size):
    assert_only_protocol_outcomes(LAYERED.encode() + data, chunk_size)


# ---------------------------------------------------------------- recordings

def test_layered_recording_is_the_wire_bytes_and_replays_frame_for_frame(tmp_path):
    path = tmp_path / "layered.nb"
    with RecordingWriter(path, LAYERED) as writer:
        for raw in FRAMES[:-1]:
            writer.write_frame(raw)
        writer.write_frame(decode_frame(FRAMES[-1], residual=(1, K)))  # a Frame object encodes itself
        with pytest.raises(LocalProtocolError, match="16 bytes, got 9"):
            writer.write_frame(encode_frame([1, 1, 1, 1, 1, 1], 0, 0, 0))
    assert path.read_bytes() == STREAM
    rec = read_recording(path)
    assert rec.header == LAYERED and rec.raw_frames == FRAMES
    live = [e.frame for e in run(StreamDecoder(), [STREAM])[0][1:-1]]
    assert rec.frames == live


def test_nine_byte_recordings_refuse_layered_frames(tmp_path):
    with RecordingWriter(tmp_path / "old.nb", SessionHeader(fps=25, model_fingerprint=FP)) as writer:
        with pytest.raises(LocalProtocolError, match="9 bytes, got 16"):
            writer.write_frame(FRAMES[0])


def test_every_known_layout_is_within_the_budget():
    assert all(1 <= len(channels) <= MAX_RESIDUAL_BYTES for channels in LAYOUTS.values())
