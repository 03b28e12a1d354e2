"""The hand-written arithmetic coder: exact round trips and compression that follows the data."""

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lab.evaluation.arithmetic import (
    AdaptiveModel,
    ArithmeticDecoder,
    ArithmeticEncoder,
    SignedIntegerCoder,
    UniformModel,
)


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 64).flatmap(lambda n: st.tuples(st.just(n), st.lists(st.integers(0, n - 1), max_size=400))))
def test_adaptive_round_trip(case):
    n, symbols = case
    enc, model = ArithmeticEncoder(), AdaptiveModel(n)
    for s in symbols:
        enc.encode(model, s)
    data = enc.finish()
    dec, model2 = ArithmeticDecoder(data), AdaptiveModel(n)
    assert [dec.decode(model2) for _ in symbols] == symbols


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(-40000, 40000) | st.integers(-20, 20), max_size=300),
       st.integers(1, 20))
def test_signed_integers_with_escape_round_trip(values, radius):
    values = [max(-32768, min(32767, v)) for v in values]
    enc, coder = ArithmeticEncoder(), SignedIntegerCoder(radius=radius)
    for v in values:
        coder.encode(enc, v)
    dec, coder2 = ArithmeticDecoder(enc.finish()), SignedIntegerCoder(radius=radius)
    assert [coder2.decode(dec) for _ in values] == values


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.integers(0, 255)), max_size=200))
def test_mixed_models_in_one_stream(pairs):
    """Several models interleaved in one codeword, as the FAP coders use them."""
    flag, raw = AdaptiveModel(2), UniformModel(256)
    enc = ArithmeticEncoder()
    for b, v in pairs:
        enc.encode(flag, int(b))
        enc.encode(raw, v)
    dec, flag2 = ArithmeticDecoder(enc.finish()), AdaptiveModel(2)
    assert [(bool(dec.decode(flag2)), dec.decode(raw)) for _ in pairs] == pairs


def test_adaptation_compresses_a_skewed_source():
    rng = random.Random(1)
    symbols = [0 if rng.random() < 0.95 else rng.randrange(1, 16) for _ in range(4000)]
    enc, model = ArithmeticEncoder(), AdaptiveModel(16)
    for s in symbols:
        enc.encode(model, s)
    bits = 8 * len(enc.finish())
    # entropy of the source ~0.47 bit/symbol; a static uniform model would need 4
    assert bits / len(symbols) < 0.7


def test_empty_stream_and_bad_symbol():
    assert len(ArithmeticEncoder().finish()) == 1
    with pytest.raises(ValueError):
        ArithmeticEncoder().encode(AdaptiveModel(3), 3)
