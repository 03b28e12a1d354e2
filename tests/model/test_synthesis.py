"""Eq. 11 and the FAP values the synthesizer animates."""

import numpy as np
import pytest

from protocol.model import FapSynthesizer
from protocol.model.structure import MEASURE_KEYS
from protocol.model.synthesis import table_vi
from protocol.vocabulary import EXPRESSIONS

H = EXPRESSIONS.index("happiness")


def test_neutral_gives_zero_and_apex_gives_f_max(model):
    s = FapSynthesizer(model)
    assert all(v == 0.0 for v in s.amplitudes(np.full(6, 1 / 6)).values())
    amp = s.amplitudes(np.eye(6)[H])
    for j, k in enumerate(MEASURE_KEYS):
        if s.span[H, j] > 1e-6:
            assert amp[k] == pytest.approx(model.f_max[H, j])
        else:
            assert amp[k] == 0.0


def test_cheeks_41_42_move_with_happiness(model):
    amp = FapSynthesizer(model).amplitudes(np.eye(6)[H] * 0.7 + 0.05)
    assert amp["41"] > 0 and amp["42"] > 0


def test_eq11_edge_cases(model):
    s = FapSynthesizer(model)
    # p_c <= p_n -> 0: a distribution leaning away from happiness gives no happiness FAP.
    p = np.array([0.17, 0.17, 0.17, 0.17, 0.16, 0.16])
    j59 = MEASURE_KEYS.index("59")
    if s.probabilities(p)[j59] <= s.neutral[j59]:
        assert s.amplitudes(p)["59"] == 0.0
    below = np.full(6, 1 / 6) - 1e-3 * (s.apex[:, j59] - s.neutral[j59])
    below = np.clip(below, 0, None) / np.clip(below, 0, None).sum()
    assert s.probabilities(below)[j59] <= s.neutral[j59] + 1e-15
    assert s.amplitudes(below)["59"] == 0.0
    # p_a == p_n guarded -> 0 (no division by zero, no NaN).
    s.span = s.span.copy()
    s.span[H, j59] = 0.0
    amp = s.amplitudes(np.eye(6)[H])
    assert amp["59"] == 0.0 and all(np.isfinite(list(amp.values())))
    # Clamped to [0, f_max] even if p_c overshoots p_a.
    s2 = FapSynthesizer(model)
    s2.span = s2.span * 0.5
    assert s2.amplitudes(np.eye(6)[H])["59"] == pytest.approx(model.f_max[H, j59])


def test_signed_fap_values_combine_opposites(model):
    s = FapSynthesizer(model)
    p = np.eye(6)[EXPRESSIONS.index("anger")] * 0.9 + 0.1 / 6
    amp, fv = s.amplitudes(p), s.fap_values(p)
    assert fv[31] == pytest.approx(amp["31"] - amp["31_"])
    assert fv[3] == pytest.approx(amp["3"])
    assert set(fv) == {int(k.rstrip("_")) for k in MEASURE_KEYS}


def test_vectorized_equals_single(model, rng):
    s = FapSynthesizer(model)
    P = rng.dirichlet(np.ones(6), size=20)
    many = s.amplitudes_many(P)
    for p, row in zip(P, many):
        assert list(s.amplitudes(p).values()) == pytest.approx(list(row))
    assert s.fap_values_many(P).shape == (20, len(s.fap_numbers))


def test_table_vi_for_every_expression(model):
    for e in EXPRESSIONS:
        rows = table_vi(model, e)
        assert rows, e
        for key, p_n, p_a, f_max in rows:
            assert 0 <= p_n < p_a <= 1 and f_max >= 0
    assert {"41", "42", "59", "60"} <= {r[0] for r in table_vi(model, "happiness")}


def test_bad_distribution_is_refused(model):
    with pytest.raises(ValueError, match="six expression probabilities"):
        FapSynthesizer(model).probabilities([0.5, 0.5])
