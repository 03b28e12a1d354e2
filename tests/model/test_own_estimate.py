"""The generic stills' second reading: FAPs estimated against the person's calm face, read by the own nodes."""

import json

import numpy as np
import pytest

from protocol.model import ExpressionModel, ModelError
from protocol.model.model import JSON_NAME
from protocol.model.own_estimate import OwnFapEstimate
from protocol.model.structure import MEASURE_KEYS

SHAPES = ("browDownLeft", "mouthSmileLeft", "jawOpen")


def _estimate(rng) -> OwnFapEstimate:
    n_in, n = len(MEASURE_KEYS) + len(SHAPES), len(MEASURE_KEYS)
    return OwnFapEstimate(SHAPES, rng.normal(0, 5, n_in), rng.uniform(5, 50, n_in), rng.normal(0, 30, (n_in, n)),
                          rng.normal(0, 10, n), rng.uniform(10, 40, n))


def test_the_map_travels_in_the_model_file_and_the_fingerprint_covers_it(model, rng, tmp_path):
    with_map = model.replace(generic_direct_reading=None, own_estimate=_estimate(rng))
    with_map.save(tmp_path)
    again = ExpressionModel.load(tmp_path)
    assert again.json_object() == with_map.json_object()
    assert again.fingerprint == with_map.fingerprint != model.replace(generic_direct_reading=None, own_estimate=None).fingerprint
    other = model.replace(generic_direct_reading=None, own_estimate=_estimate(rng))
    assert other.fingerprint != with_map.fingerprint


def test_a_generic_still_with_blendshapes_is_read_by_both_node_sets(model, rng):
    m = model.replace(generic_direct_reading=None, own_estimate=_estimate(rng))
    x = rng.normal(0, 60, (4, len(MEASURE_KEYS)))
    x[0, 3] = np.nan
    shapes = rng.uniform(0, 1, (4, len(SHAPES)))
    c = m.compiled
    generic = c.likelihood_many(m.discretize_array(x, "generic"), "generic")
    own = c.soft_likelihood_many(m.own_estimate.level_weights(x, shapes, m.thresholds), "own")
    np.testing.assert_allclose(m.likelihood_many(x, "generic", shapes), generic * own, rtol=1e-12)
    # no blendshapes, or FAPs measured against the person's own calm face: one reading
    np.testing.assert_allclose(m.likelihood_many(x, "generic"), generic, rtol=1e-12)
    np.testing.assert_allclose(m.likelihood_many(x, "own", shapes),
                               c.likelihood_many(m.discretize_array(x, "own"), "own"), rtol=1e-12)
    assert not np.allclose(generic * own / (generic * own).sum(1, keepdims=True),
                           generic / generic.sum(1, keepdims=True), atol=1e-3)


def test_an_unobserved_fap_stays_unobserved_and_a_missing_blendshape_counts_as_its_mean(rng):
    est = _estimate(rng)
    x = rng.normal(0, 60, (1, len(MEASURE_KEYS)))
    x[0, [2, 7]] = np.nan
    out = est.estimate(x, rng.uniform(0, 1, (1, len(SHAPES))))
    assert np.isnan(out[0, [2, 7]]).all() and np.isfinite(np.delete(out[0], [2, 7])).all()
    scores = est.scores({"jawOpen": 0.7})
    n = len(MEASURE_KEYS)
    np.testing.assert_allclose(scores, [est.mean[n], est.mean[n + 1], 0.7])


def test_a_malformed_map_in_the_file_is_a_model_error(model, rng, tmp_path):
    model.replace(generic_direct_reading=None, own_estimate=_estimate(rng)).save(tmp_path)
    js = tmp_path / JSON_NAME
    meta = json.loads(js.read_text())
    meta["own_estimate"]["weights"] = meta["own_estimate"]["weights"][:-1]
    js.write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="own estimate: weights"):
        ExpressionModel.load(tmp_path)


def test_the_filter_reads_a_generic_frame_with_its_blendshapes(model, rng):
    from protocol.model import ExpressionFilter

    m = model.replace(generic_direct_reading=None, own_estimate=_estimate(rng))
    values = dict(zip(MEASURE_KEYS, rng.normal(0, 60, len(MEASURE_KEYS))))
    shapes = rng.uniform(0, 1, len(SHAPES))
    lik = m.likelihood_many(m.values_vector(values)[None], "generic", shapes[None])[0]
    lik = (lik / lik.max()) ** m.still_weight("generic")
    still = ExpressionFilter(m).classify(values, "generic", shapes)
    prior = ExpressionFilter(m).classify({}, "own")  # no evidence: the filter's still prior
    np.testing.assert_allclose(still, lik * prior / (lik * prior).sum(), rtol=1e-9)
    f = ExpressionFilter(m)
    assert not np.allclose(f.update(values, 0.0, "generic", shapes), ExpressionFilter(m).update(values, 0.0, "generic"))


def test_soft_evidence_is_linear_in_each_faps_level_weights_and_one_hot_is_hard_evidence(model, rng):
    c = model.compiled
    levels = rng.integers(0, 3, (1, len(MEASURE_KEYS)))
    levels[0, 5] = -1
    one_hot = np.zeros((1, len(MEASURE_KEYS), 3))
    for j, lv in enumerate(levels[0]):
        one_hot[0, j] = 1.0 if lv < 0 else np.eye(3)[lv]
    np.testing.assert_allclose(c.soft_likelihood_many(one_hot, "own"), c.likelihood_many(levels, "own"), rtol=1e-12)
    j, w = 12, np.array([0.2, 0.5, 0.3])
    q = one_hot.copy()
    q[0, j] = w
    by_level = []
    for lv in range(3):
        hard = levels.copy()
        hard[0, j] = lv
        by_level.append(c.likelihood_many(hard, "own")[0])
    np.testing.assert_allclose(c.soft_likelihood_many(q, "own")[0], w @ np.array(by_level), rtol=1e-12)


def test_the_level_weights_are_the_gaussian_mass_between_the_cut_points(model, rng):
    from math import erf, sqrt

    n_in, n = len(MEASURE_KEYS) + len(SHAPES), len(MEASURE_KEYS)
    bias, sd = rng.normal(0, 40, n), rng.uniform(10, 40, n)
    est = OwnFapEstimate(SHAPES, np.zeros(n_in), np.ones(n_in), np.zeros((n_in, n)), bias, sd)  # estimate = bias
    x = rng.normal(0, 60, (2, n))
    x[1, 4] = np.nan
    q = est.level_weights(x, np.zeros((2, len(SHAPES))), model.thresholds)
    cdf = lambda v, j: 0.5 * (1 + erf((v - bias[j]) / (sd[j] * sqrt(2))))  # noqa: E731
    for j in (0, 7, 20):
        lo, hi = model.thresholds[j]
        np.testing.assert_allclose(q[0, j], [cdf(lo, j), cdf(hi, j) - cdf(lo, j), 1 - cdf(hi, j)], atol=1e-12)
    np.testing.assert_allclose(q.sum(-1)[~np.isnan(x)], 1.0, atol=1e-12)
    assert (q[1, 4] == 1.0).all()  # unobserved: every level counts, the FAP sums out
