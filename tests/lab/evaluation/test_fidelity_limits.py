"""lab.evaluation.fidelity_limits' maps from P to FAPs, on tracks whose answer is known."""

import numpy as np
import pytest

from lab.evaluation.fidelity_limits import bent, per_clip_least_squares, powered, shifted


def test_the_per_clip_fit_recovers_a_linear_map_exactly():
    rng = np.random.default_rng(0)
    p = rng.dirichlet(np.ones(6), size=50)
    measured = p @ np.array([90.0, -20, 5, 0, 30, -10]) + 7.0
    measured[3] = np.nan  # not measured on one frame: ignored by the fit, still rebuilt
    rebuilt = per_clip_least_squares(p, 31, measured)
    ok = np.isfinite(measured)
    np.testing.assert_allclose(rebuilt[ok], measured[ok], atol=1e-9)
    assert np.isfinite(rebuilt[3])


def test_shifted_takes_later_frames_and_holds_the_ends():
    p = np.arange(5)[:, None] * np.ones((1, 6))
    assert shifted(p, 2)[:, 0].tolist() == [2, 3, 4, 4, 4]
    assert shifted(p, -1)[:, 0].tolist() == [0, 0, 1, 2, 3]


def test_powered_keeps_distributions_and_the_order():
    p = np.array([[0.5, 0.3, 0.1, 0.05, 0.03, 0.02], [1 / 6] * 6])
    for gamma in (0.5, 2.0):
        q = powered(p, gamma)
        np.testing.assert_allclose(q.sum(axis=1), 1.0)
        assert (np.argsort(q[0]) == np.argsort(p[0])).all()
        np.testing.assert_allclose(q[1], 1 / 6)  # uniform (neutral) stays uniform
    assert powered(p, 2.0)[0, 0] > p[0, 0] > powered(p, 0.5)[0, 0]


def test_fitted_to_frames_recovers_the_distribution_that_made_the_faps():
    from types import SimpleNamespace

    from lab.evaluation.fidelity_limits import fitted_to_frames, linear_map
    from protocol.model import ExpressionModel, FapSynthesizer

    synth = FapSynthesizer(ExpressionModel.load())
    g = linear_map(synth)
    rng = np.random.default_rng(1)
    truth = rng.dirichlet(np.ones(6), size=20)
    values = truth @ g  # FAPs exactly as Eq. 11 rebuilds them from `truth`, one-way FAPs left out (clipped there)
    one_way = synth.describe()["one_way"]
    measured = {f: values[:, j].copy() for j, f in enumerate(synth.fap_numbers) if not one_way[j]}
    measured[31][4] = np.nan  # one FAP missing on one frame: the others still fix q
    for f in measured:
        measured[f][7] = np.nan  # nothing measured on frame 7: its P is kept
    sent = np.full((20, 6), 1 / 6)
    q = fitted_to_frames(synth, SimpleNamespace(p=sent, measured=measured))
    np.testing.assert_allclose(q.sum(axis=1), 1.0)
    assert (q >= 0).all()
    fitted = np.arange(20) != 7
    np.testing.assert_allclose(q[fitted], truth[fitted], atol=1e-4)
    np.testing.assert_allclose(q[7], sent[7])


def test_bent_keeps_order_and_sign_and_bends_the_scale():
    x = np.array([-40.0, -1.0, 0.0, 1.0, 9.0, 100.0])
    rebuilt = bent(lambda p, f, m: x, 0.5)(None, 31, None)
    np.testing.assert_allclose(rebuilt, [-np.sqrt(40), -1, 0, 1, 3, 10])
    assert (np.diff(bent(lambda p, f, m: x, 2.0)(None, 31, None)) > 0).all()  # monotone either way


def test_on_log_p_is_the_direction_applied_to_log_p():
    from lab.evaluation.fidelity_limits import linear_map, on_log_p
    from protocol.model import ExpressionModel, FapSynthesizer

    synth = FapSynthesizer(ExpressionModel.load())
    p = np.random.default_rng(2).dirichlet(np.ones(6), size=10)
    j = synth.fap_numbers.index(31)
    np.testing.assert_allclose(on_log_p(synth, 1e-3)(p, 31, None), np.log(p + 1e-3) @ linear_map(synth)[:, j])
