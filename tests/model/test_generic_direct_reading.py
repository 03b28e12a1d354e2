"""The generic stills' direct reading: FAPs and blendshape scores, a seventh class "calm", and a still read as
c * uniform + (1 - c) * (the BN tempered times the reading) (`ExpressionModel.still_likelihood_many`)."""

import numpy as np
import pytest

from protocol.model import ExpressionFilter
from protocol.model.direct_reading import DirectReading, DirectReadingError
from protocol.model.model import ExpressionModel, ModelError
from protocol.model.structure import MEASURE_KEYS
from tests.model.test_direct_reading import KEYS, _values
from tests.model.test_dynamics import apex_values


def _reading(model, exponent=1.0, calm_slope=0.0, favour=5):
    """A 7-class reading over KEYS and the own estimate's blendshapes: FAP 3 raises `favour`, the
    first blendshape raises calm by `calm_slope` per unit of its standardised score."""
    shapes = model.own_estimate.blendshapes
    n = len(KEYS) + len(shapes)
    weights = np.zeros((n + 1, 7))
    weights[0, favour] = 2.0
    weights[len(KEYS), 6] = calm_slope
    return DirectReading(KEYS, np.zeros(n), np.ones(n), weights, exponent, "test", shapes)


def _shapes(model, first=0.0):
    s = np.zeros(len(model.own_estimate.blendshapes))
    s[0] = first
    return s


def test_the_calm_class_is_read_beside_six_expressions_and_missing_scores_count_as_their_mean(model):
    r = _reading(model, calm_slope=3.0)
    assert r.reads_calm
    x = _values(f3=1.0)[None]
    c = r.calm_probability(x, _shapes(model, 2.0)[None])[0]
    z = np.zeros(7)
    z[5], z[6] = 2.0, 6.0
    np.testing.assert_allclose(c, np.exp(z[6]) / np.exp(z).sum())
    assert r.log_evidence(x, _shapes(model, 2.0)[None]).shape == (1, 6)
    np.testing.assert_allclose(r.calm_probability(x)[0], r.calm_probability(x, _shapes(model)[None])[0])
    own_kind = DirectReading(KEYS, np.zeros(len(KEYS)), np.ones(len(KEYS)), np.zeros((len(KEYS) + 1, 6)), 1.0)
    assert not own_kind.reads_calm
    with pytest.raises(DirectReadingError, match="calm class"):
        own_kind.calm_probability(x)
    with pytest.raises(DirectReadingError, match="6 columns"):
        DirectReading(KEYS, np.zeros(len(KEYS)), np.ones(len(KEYS)), np.zeros((len(KEYS) + 1, 5)), 1.0)


def test_a_generic_still_is_mixed_with_the_uniform_by_its_calm_probability(model):
    bn = model.replace(generic_direct_reading=None)
    values = dict(zip(MEASURE_KEYS, apex_values(model, "happiness")))
    values["3"] = 1.0
    shapes = _shapes(model, 2.0)
    p_bn = ExpressionFilter(bn).classify(values, "generic", shapes)
    for slope in (0.0, 3.0, 30.0):
        m = model.replace(generic_direct_reading=_reading(model, exponent=0.5, calm_slope=slope))
        x, s = m.values_vector(values)[None], shapes[None]
        c = m.generic_direct_reading.calm_probability(x, s)[0]
        q = np.exp(m.generic_direct_reading.log_evidence(x, s))[0] ** 0.5
        product = p_bn * q / np.sum(p_bn * q)
        got = ExpressionFilter(m).classify(values, "generic", shapes)
        np.testing.assert_allclose(got, (1 - c) * product + c / 6, rtol=1e-9)
        if c < 0.999:  # (at c = 1 every class ties)
            assert got.argmax() == product.argmax()  # the gate says how sure, never which
    assert c > 0.999 and np.ptp(got) < 1e-3  # a still read as calm reads neutral


def test_own_stills_and_video_frames_do_not_read_the_generic_reading(model):
    values = dict(zip(MEASURE_KEYS, apex_values(model, "happiness")))
    a = ExpressionFilter(model.replace(generic_direct_reading=None))
    b = ExpressionFilter(model.replace(generic_direct_reading=_reading(model, calm_slope=30.0)))
    np.testing.assert_array_equal(a.classify(values), b.classify(values))
    for t in range(5):
        np.testing.assert_array_equal(a.update(values, t / 30), b.update(values, t / 30))


def test_the_reading_must_read_the_own_estimates_blendshapes_and_survives_the_file(model, tmp_path):
    r = _reading(model, exponent=0.7, calm_slope=1.0)
    m = model.replace(generic_direct_reading=r)
    m.save(tmp_path)
    back = ExpressionModel.load(tmp_path)
    assert back.generic_direct_reading.blendshapes == r.blendshapes and back.generic_direct_reading.reads_calm
    assert back.fingerprint == m.fingerprint != model.replace(generic_direct_reading=None).fingerprint
    shuffled = DirectReading(r.keys, r.mean, r.scale, r.weights, 1.0, "", r.blendshapes[::-1])
    with pytest.raises(ModelError, match="blendshapes"):
        model.replace(generic_direct_reading=shuffled)
    with pytest.raises(ModelError, match="blendshapes"):
        model.replace(own_estimate=None, generic_direct_reading=r)
