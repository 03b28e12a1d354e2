"""Eq. 11 and the FAP values the synthesizer animates."""

import numpy as np
import pytest

from protocol.model import FapSynthesizer
from protocol.model.structure import MEASURE_KEYS
from protocol.model.synthesis import MIN_SPAN, table_vi
from protocol.vocabulary import EXPRESSIONS

H = EXPRESSIONS.index("happiness")


def test_neutral_gives_zero_and_apex_gives_f_max(model):
    s = FapSynthesizer(model)
    assert all(v == 0.0 for v in s.amplitudes(np.full(6, 1 / 6)).values())
    amp = s.amplitudes(np.eye(6)[H])
    for j, k in enumerate(MEASURE_KEYS):
        if s.span[H, j] >= MIN_SPAN:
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


def test_a_fap_the_dominant_expression_barely_moves_stays_still(model):
    """Eq. 11 divides by p_a - p_n of the dominant expression: a near-zero span must not turn
    the rise other expressions give a FAP into its full f_max (a neutral-looking face with fear
    slightly ahead once opened the jaw wide)."""
    F, S = EXPRESSIONS.index("fear"), EXPRESSIONS.index("surprise")
    j = MEASURE_KEYS.index("3")
    p = np.full(6, 0.1125)
    p[F], p[S] = 0.3, 0.25  # fear dominant; surprise raises P(FAP 3)

    def synthesizer(fear_apex: float) -> FapSynthesizer:
        s = FapSynthesizer(model)
        s.apex = s.apex.copy()
        s.apex[:, j] = 0.1
        s.apex[F, j], s.apex[S, j] = fear_apex, 0.5
        s.neutral = s.apex.mean(axis=0)
        s.span = s.apex - s.neutral
        s.f_max = np.full_like(s.f_max, 100.0)
        return s

    barely = synthesizer(0.192)  # fear's span 0.01: fear does not open the jaw
    assert 0 < barely.span[F, j] < MIN_SPAN
    assert barely.probabilities(p)[j] > barely.neutral[j] + 0.04  # the rise comes from surprise
    assert barely.amplitudes(p)["3"] == 0.0
    moves = synthesizer(0.25)  # fear's span 0.058: Eq. 11 applies, ratio 0.91
    rise = moves.probabilities(p)[j] - moves.neutral[j]
    assert moves.amplitudes(p)["3"] == pytest.approx(100.0 * rise / moves.span[F, j])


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
