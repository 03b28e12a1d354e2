"""Eq. 11 (one calibrated ratio per FAP) and the FAP values the synthesizer animates."""

import numpy as np
import pytest

from protocol.model import FapSynthesizer
from protocol.model.structure import MEASURE_KEYS
from protocol.model.synthesis import MIN_SPAN, default_gains, table_vi
from protocol.vocabulary import EXPRESSIONS

H = EXPRESSIONS.index("happiness")
UNIFORM = np.full(6, 1 / 6)


def mix(a, t):
    """a * onehot(t) + (1 - a) * uniform: expression t at intensity a."""
    return a * np.eye(6)[t] + (1 - a) * UNIFORM


@pytest.fixture(scope="module")
def paper(model):
    """The synthesis with the paper's calibration (no learned gains)."""
    return FapSynthesizer(model.replace(synthesis_gain=None))


def test_neutral_gives_exactly_zero(model, paper):
    for s in (FapSynthesizer(model), paper):
        assert all(v == 0.0 for v in s.amplitudes(UNIFORM).values())
        assert all(v == 0.0 for v in s.fap_values(UNIFORM).values())


def test_paper_calibration_the_calibrating_expressions_apex_gives_its_f_max(paper, model):
    """Without learned gains, each FAP is calibrated on the expression whose apex moves it most
    (Table VI): that expression at intensity a gives a * f_max, the others their BN share of it."""
    top = paper.span.argmax(axis=0)
    for j, k in enumerate(MEASURE_KEYS):
        t = int(top[j])
        if paper.span[t, j] < MIN_SPAN:
            assert paper.gain[j] == 0.0
            continue
        for a in (0.3, 1.0):
            assert paper.amplitudes(mix(a, t))[k] == pytest.approx(a * model.f_max[t, j])
        other = (t + 1) % 6
        want = paper.span[other, j] / paper.span[t, j] * model.f_max[t, j]
        assert paper.amplitudes(np.eye(6)[other])[k] == pytest.approx(want)


def test_amplitudes_are_linear_in_p_so_a_flipping_arg_max_makes_no_jump(model):
    """The old Eq. 11 switched f_max / (p_a - p_n) with the arg max: two near-equal expressions
    swapping places moved a FAP by up to its whole f_max between two frames."""
    s = FapSynthesizer(model)
    a = np.full(6, 0.1)
    a[EXPRESSIONS.index("fear")], a[EXPRESSIONS.index("surprise")] = 0.2501, 0.2499
    b = a.copy()
    b[[4, 5]] = b[[5, 4]]  # the arg max flips
    step = np.abs(s.fap_values_many(a[None]) - s.fap_values_many(b[None])).max()
    assert step < 0.01 * max(1.0, np.abs(s.fap_values_many(np.eye(6))).max())
    p, q = np.random.default_rng(0).dirichlet(np.ones(6), 2)
    both = s.amplitudes_many(np.array([p, q, 0.3 * p + 0.7 * q]))
    np.testing.assert_allclose(both[2], 0.3 * both[0] + 0.7 * both[1], atol=1e-9)


def test_learned_gains_are_used_and_intensity_is_monotone(model):
    gains = {k: 100.0 * (i + 1) for i, k in enumerate(MEASURE_KEYS)}
    s = FapSynthesizer(model.replace(synthesis_gain=gains))
    j = MEASURE_KEYS.index("59")
    p = mix(0.6, H)
    assert s.amplitudes(p)["59"] == pytest.approx(gains["59"] * (s.probabilities(p)[j] - s.neutral[j]))
    series = [s.fap_values(mix(a, H))[59] for a in np.linspace(0, 1, 11)]
    assert series[0] == 0.0 and all(b > a for a, b in zip(series, series[1:]))  # a smile grows with P


def test_a_fap_can_go_below_neutral_but_the_jaw_never_closes_past_shut(model):
    s = FapSynthesizer(model)
    fv = [s.fap_values(np.eye(6)[t]) for t in range(6)]
    bidirectional = [n for n in s.fap_numbers if n not in (3, 41, 42)]
    assert any(v[n] < 0 for v in fv for n in bidirectional)  # e.g. brows lowered in anger
    assert all(v[n] >= 0 for v in fv for n in (3, 41, 42))  # MPEG-4: open_jaw, lift_cheek are one-way


def test_cheeks_41_42_move_with_happiness(model):
    fv = FapSynthesizer(model).fap_values(mix(0.7, H))
    assert fv[41] > 0 and fv[42] > 0


def test_new_cpts_drop_gains_fitted_for_the_old_ones(model):
    fitted = model.replace(synthesis_gain={k: 1.0 for k in MEASURE_KEYS})
    assert fitted.replace(cpts=fitted.cpts).synthesis_gain is None
    assert fitted.replace(stay=0.5).synthesis_gain is not None


def test_default_gains_guard_a_fap_no_expression_moves(paper):
    apex = np.full((6, 2), 0.3)
    apex[0, 1] = 0.3 + 1e-3  # a span far below MIN_SPAN
    g = default_gains(apex, apex.mean(axis=0), np.full((6, 2), 100.0))
    assert g.tolist() == [0.0, 0.0] and np.all(np.isfinite(g))


def test_signed_fap_values_combine_opposites(model):
    s = FapSynthesizer(model)
    p = np.eye(6)[EXPRESSIONS.index("anger")] * 0.9 + 0.1 / 6
    amp, fv = s.amplitudes(p), s.fap_values(p)
    assert fv[31] == pytest.approx(amp["31"] - amp["31_"])
    assert fv[3] == pytest.approx(max(amp["3"], 0.0))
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
