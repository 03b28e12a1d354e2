"""The 9-byte frame: quantisation, bounds, angle clamp, validation, golden bytes."""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.frame import (
    ANGLE_STEP_DEG, FRAME_SIZE, PROBABILITY_STEP, Frame, decode_frame, encode_frame, quantize_angle,
    quantize_probabilities,
)
from protocol.vocabulary import EXPRESSIONS

STEP = Fraction(1, 255)
TIGHT_BOUND = Fraction(5, 6) * STEP  # proved in protocol/frame.py's docstring
HALF_STEP = STEP / 2  # the 1/510

weights = st.floats(min_value=0.0, max_value=1e6, allow_nan=False, allow_infinity=False)
probability_vectors = st.lists(weights, min_size=6, max_size=6).filter(lambda p: sum(p) > 0)
# Values that sit exactly on or near thirds, sixths and halves of a step stress the tie handling.
fractional_vectors = st.lists(st.integers(0, 255 * 6), min_size=6, max_size=6).filter(any).map(
    lambda v: [x / 6 for x in v])


def exact_targets(p):
    """255 * p_i / sum(p) as exact fractions of the floats' binary values."""
    values = [Fraction(float(x)) for x in p]
    total = sum(values)
    return [255 * v / total for v in values]


def max_error(q, targets):
    return max(abs(qi - t) for qi, t in zip(q, targets)) / 255


def best_possible_error(targets):
    """Smallest max error over every floor/ceil rounding that sums to 255 (brute force, 64 cases)."""
    floors = [math.floor(t) for t in targets]
    best = None
    for ups in itertools.product((0, 1), repeat=6):
        q = [f + u for f, u in zip(floors, ups)]
        if sum(q) == 255:
            err = max_error(q, targets)
            best = err if best is None else min(best, err)
    return best


@settings(max_examples=400, deadline=None)
@given(st.one_of(probability_vectors, fractional_vectors))
@example([1, 1, 1, 1, 1, 1])
@example([0, 0, 0, 0, 0, 1e-300])
@example([5e-324, 0, 0, 0, 0, 5e-324])
def test_quantized_bytes_sum_to_255_and_meet_the_tight_bound(p):
    q = quantize_probabilities(p)
    assert len(q) == 6 and all(isinstance(v, int) and 0 <= v <= 255 for v in q)
    assert sum(q) == 255
    targets = exact_targets(p)
    assert max_error(q, targets) <= TIGHT_BOUND
    # Largest remainder is minimax-optimal among sum-preserving roundings.
    assert max_error(q, targets) == best_possible_error(targets)


@settings(max_examples=400, deadline=None)
@given(st.one_of(probability_vectors, fractional_vectors))
def test_half_step_bound_holds_whenever_any_quantiser_could_meet_it(p):
    targets = exact_targets(p)
    remainders = [t - math.floor(t) for t in targets]
    k = int(sum(remainders))
    achievable = sum(r > Fraction(1, 2) for r in remainders) <= k <= sum(r >= Fraction(1, 2) for r in remainders)
    assume(achievable)
    assert max_error(quantize_probabilities(p), targets) <= HALF_STEP


def test_half_step_bound_is_impossible_for_some_inputs():
    # Every remainder is 1/6: one unit must be added and that value is off by 5/6 step.
    targets = [Fraction(43 * 6 + 1, 6)] * 2 + [Fraction(42 * 6 + 1, 6)] * 4
    assert sum(targets) == 255
    p = [float(t / 255) for t in targets]
    q = quantize_probabilities(p)
    err = max_error(q, exact_targets(p))
    assert err > HALF_STEP
    assert abs(err - TIGHT_BOUND) < Fraction(1, 10**9)  # the bound is reached (up to float input)
    assert best_possible_error(exact_targets(p)) == err  # and no quantiser does better


def test_ties_go_to_the_lower_index():
    assert quantize_probabilities([1, 1, 1, 1, 1, 1]) == (43, 43, 43, 42, 42, 42)
    assert quantize_probabilities([0, 0, 0, 0, 1, 1]) == (0, 0, 0, 0, 128, 127)
    assert quantize_probabilities([1, 0, 0, 0, 0, 1]) == (128, 0, 0, 0, 0, 127)


@settings(max_examples=200, deadline=None)
@given(probability_vectors, st.integers(-20, 20))
def test_quantisation_ignores_the_input_scale(p, exponent):
    scaled = [math.ldexp(x, exponent) for x in p]  # exact scaling by a power of two
    assume(all(math.isfinite(x) for x in scaled) and sum(scaled) > 0)
    assume(all(x == 0 or math.ldexp(s, -exponent) == x for x, s in zip(p, scaled)))  # no underflow
    assert quantize_probabilities(scaled) == quantize_probabilities(p)


def _parts_of_255(cuts):
    """Six non-negative ints summing to 255, from five sorted cut points in 0..255."""
    bounds = [0, *sorted(cuts), 255]
    return [b - a for a, b in zip(bounds, bounds[1:])]


valid_frames = st.tuples(
    st.lists(st.integers(0, 255), min_size=5, max_size=5).map(_parts_of_255),
    st.lists(st.integers(-127, 127), min_size=3, max_size=3),
).map(lambda t: bytes(t[0]) + bytes(a & 0xFF for a in t[1]))


@settings(max_examples=500, deadline=None)
@given(valid_frames)
def test_every_valid_frame_survives_decode_then_encode(raw):
    frame = decode_frame(raw)
    assert frame.encode() == raw
    assert all(p == b / 255 for p, b in zip(frame.probabilities, raw[:6]))


@settings(max_examples=300, deadline=None)
@given(probability_vectors, st.floats(-90, 90), st.floats(-90, 90), st.floats(-90, 90))
def test_round_trip_error_bounds(p, yaw, pitch, roll):
    raw = encode_frame(p, yaw, pitch, roll)
    assert len(raw) == FRAME_SIZE
    frame = decode_frame(raw)
    total = sum(p)
    for got, want in zip(frame.probabilities, p):
        assert abs(got - want / total) <= float(TIGHT_BOUND) + 1e-12
    for got, want in zip((frame.yaw, frame.pitch, frame.roll), (yaw, pitch, roll)):
        assert abs(got - want) <= ANGLE_STEP_DEG / 2 + 1e-9
        assert abs(got - want) <= 0.36


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6))
def test_angles_clamp_to_90_and_are_sign_symmetric(angle):
    steps = quantize_angle(angle)
    assert -127 <= steps <= 127  # so 0x80 (-128) is never written
    assert quantize_angle(-angle) == -steps
    if abs(angle) >= 90:
        assert steps == math.copysign(127, angle)
        assert decode_frame(encode_frame([1] * 6, angle, 0, 0)).yaw == math.copysign(90.0, angle)


def test_constants():
    assert PROBABILITY_STEP == 1 / 255
    assert ANGLE_STEP_DEG == 90 / 127
    assert FRAME_SIZE == 9


# Golden vectors: a silent change of the byte layout or rounding fails here.
GOLDEN = [
    # (probabilities, yaw, pitch, roll) -> hex
    (([1, 0, 0, 0, 0, 0], 0.0, 0.0, 0.0), "ff0000000000000000"),
    (([1, 1, 1, 1, 1, 1], 90.0, -90.0, 45.0), "2b2b2b2a2a2a7f8140"),
    (([0.7, 0.1, 0.1, 0.05, 0.05, 0.0], 10.0, -20.0, 200.0), "b21a190d0d000ee47f"),
    (([0.05, 0.1, 0.15, 0.2, 0.25, 0.25], -0.3, 0.4, -1000.0), "0d1926334040000181"),
]


@pytest.mark.parametrize("args, hexbytes", GOLDEN)
def test_golden_frames(args, hexbytes):
    raw = bytes.fromhex(hexbytes)
    assert encode_frame(*args) == raw
    frame = decode_frame(raw)
    assert frame.encode() == raw


def test_golden_decoded_values():
    frame = decode_frame(bytes.fromhex("2b2b2b2a2a2a7f8140"))
    assert frame.probabilities == (43 / 255,) * 3 + (42 / 255,) * 3
    assert (frame.yaw, frame.pitch, frame.roll) == (90.0, -90.0, 64 * 90 / 127)
    assert frame.as_dict()["happiness"] == 43 / 255
    assert frame.most_likely == EXPRESSIONS[0]


@pytest.mark.parametrize("bad", [
    [1, 1, 1, 1, 1],  # five probabilities
    [1, 1, 1, 1, 1, 1, 1],
    [math.nan, 1, 1, 1, 1, 1],
    [math.inf, 1, 1, 1, 1, 1],
    [-0.1, 1, 1, 1, 1, 1],
    [0, 0, 0, 0, 0, 0],
    ["0.5", 1, 1, 1, 1, 1],
    None,
])
def test_bad_probabilities_are_local_errors(bad):
    with pytest.raises(LocalProtocolError):
        encode_frame(bad, 0, 0, 0)


@pytest.mark.parametrize("angle", [math.nan, math.inf, -math.inf, "10"])
def test_bad_angles_are_local_errors(angle):
    for args in ((angle, 0, 0), (0, angle, 0), (0, 0, angle)):
        with pytest.raises(LocalProtocolError):
            encode_frame([1] * 6, *args)


def test_frame_validates_itself():
    with pytest.raises(LocalProtocolError):
        Frame((0.5, 0.5), 0, 0, 0)
    with pytest.raises(LocalProtocolError):
        Frame((1, 0, 0, 0, 0, 0), math.nan, 0, 0)
    assert Frame([1, 0, 0, 0, 0, 0], 1, 2, 3).probabilities == (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_decoder_rejects_bad_sums_with_offset():
    stream = bytes(14) + bytes([100, 100, 54, 0, 0, 0, 0, 0, 0])
    with pytest.raises(RemoteProtocolError) as info:
        decode_frame(stream, 14, stream_offset=23)
    assert str(info.value) == "offset 23: frame bytes sum to 254, expected 255"
    assert (info.value.offset, info.value.reason) == (23, "frame bytes sum to 254, expected 255")


@pytest.mark.parametrize("position, name", [(6, "yaw"), (7, "pitch"), (8, "roll")])
def test_decoder_rejects_angle_byte_0x80(position, name):
    raw = bytearray(bytes.fromhex("ff0000000000000000"))
    raw[position] = 0x80
    with pytest.raises(RemoteProtocolError) as info:
        decode_frame(bytes(raw))
    assert info.value.offset == position
    assert name in info.value.reason


def test_decoder_rejects_short_input():
    with pytest.raises(RemoteProtocolError):
        decode_frame(bytes.fromhex("ff00000000000000"))
