"""DBN behaviour over time: no face, neutral -> apex -> neutral (Figs. 13, 20), missing FAPs."""

import numpy as np
import pytest

from protocol.model import ExpressionFilter
from protocol.model.structure import MEASURE_KEYS
from protocol.vocabulary import EXPRESSIONS

MEASURED = [k for k in MEASURE_KEYS if k not in ("41", "42")]


def apex_values(model, expression):
    """A synthetic apex: every FAP the expression makes more intense than neutral is set to
    its more likely moving level (middle or high) under that expression, the rest to 0."""
    t = EXPRESSIONS.index(expression)
    dist = model.compiled.fap_given_theta  # (6, n_fap, 3)
    intensity = dist @ np.array([0.0, 0.5, 1.0])
    rises = intensity[t] > intensity.mean(axis=0) + 0.02
    high = dist[t, :, 2] > dist[t, :, 1]
    mid = model.thresholds.mean(axis=1)
    top = model.thresholds[:, 1] * 1.2
    return np.where(rises, np.where(high, top, mid), 0.0)


def test_no_face_relaxes_toward_uniform(model):
    f = ExpressionFilter(model)
    apex = apex_values(model, "surprise")
    for _ in range(20):
        p = f.update(dict(zip(MEASURE_KEYS, apex)))
    assert p.argmax() == EXPRESSIONS.index("surprise")
    distances = []
    for _ in range(60):
        p = f.update(None)
        distances.append(np.abs(p - 1 / 6).max())
    assert all(b < a for a, b in zip(distances, distances[1:]))  # strictly toward neutral
    assert distances[-1] < 0.1 * distances[0]
    np.testing.assert_allclose(p.sum(), 1.0)


@pytest.mark.parametrize("expression", EXPRESSIONS)
def test_neutral_apex_neutral_rises_then_falls(model, expression):
    t = EXPRESSIONS.index(expression)
    apex = apex_values(model, expression)
    ramp = np.concatenate([np.zeros(10), np.linspace(0, 1, 15), np.ones(10), np.linspace(1, 0, 15), np.zeros(60)])
    values = ramp[:, None] * apex[None, :]
    values[:, [MEASURE_KEYS.index("41"), MEASURE_KEYS.index("42")]] = np.nan
    p = ExpressionFilter(model).run(values)[:, t]
    peak = int(p.argmax())
    assert 10 <= peak <= 50  # during the apex, not before
    at_peak = ExpressionFilter(model).run(values)[peak]
    assert at_peak.argmax() == t and p[peak] > 0.3
    assert abs(p[5] - 1 / 6) < 0.05 and abs(p[-1] - 1 / 6) < 0.05  # neutral before and after
    assert p[peak] > 1.5 * p[12] and p[peak] > 1.5 * p[-1]
    distance = np.abs(p[-60:] - 1 / 6)
    # relaxing back to neutral once neutral again, down to the floor the tables' float32
    # quantisation leaves between the six likelihoods of an all-low face (BIF rows: multiples of 2**-24)
    assert np.all((np.diff(distance) <= 1e-12) | (distance[1:] < 1e-7))


def test_missing_fap_is_not_low(model):
    """Dropping an observation leaves more belief than observing it as low."""
    apex = dict(zip(MEASURE_KEYS, apex_values(model, "happiness")))
    f = ExpressionFilter(model)
    h = EXPRESSIONS.index("happiness")
    observed = f.classify(apex)
    partial = {k: v for k, v in apex.items() if k not in ("59", "60")}
    as_low = {**partial, "59": 0.0, "60": 0.0}
    assert f.classify(partial)[h] > f.classify(as_low)[h]
    assert observed[h] >= f.classify(partial)[h] - 1e-12
    # And a frame with every FAP missing is exactly a prediction step.
    g = ExpressionFilter(model)
    g.update(apex)
    prior = model.predict(g.posterior)
    np.testing.assert_allclose(g.update({}), prior, atol=1e-15)


def test_neutral_face_is_near_uniform(model):
    p = ExpressionFilter(model).classify({k: 0.0 for k in MEASURED})
    assert np.abs(p - 1 / 6).max() < 0.05


def test_reset_and_classify_do_not_leak_state(model):
    f = ExpressionFilter(model)
    apex = dict(zip(MEASURE_KEYS, apex_values(model, "anger")))
    c1 = f.classify(apex)
    f.update(apex)
    f.update(apex)
    np.testing.assert_array_equal(f.classify(apex), c1)
    f.reset()
    np.testing.assert_allclose(f.posterior, np.full(6, 1 / 6))


def test_the_decay_is_per_second_not_per_frame(model):
    """The same face at 25 and 30 fps, then lost: after one second without it both streams are
    equally close to neutral; a dropped frame decays like the frames it stands for."""
    apex = dict(zip(MEASURE_KEYS, apex_values(model, "surprise")))
    ends = []
    for fps in (25.0, 30.0):
        f = ExpressionFilter(model)
        for i in range(int(fps)):
            f.update(apex, i / fps)
        start = np.abs(f.posterior - 1 / 6).max()
        for i in range(int(fps), 2 * int(fps)):
            p = f.update(None, i / fps)
        ends.append(np.abs(p - 1 / 6).max() / start)
    assert ends[0] == pytest.approx(ends[1], rel=1e-9)
    one, two = ExpressionFilter(model), ExpressionFilter(model)
    for f in (one, two):
        f.update(apex, 0.0)
    one.update(None, 1 / 30)
    one.update(None, 2 / 30)
    np.testing.assert_allclose(two.update(None, 2 / 30), one.posterior, atol=1e-15)  # frame 1/30 dropped


def test_video_frames_and_stills_use_their_own_evidence_weight(model):
    """A video frame counts P(e | Theta) ** w_frame (learned from sequences), a still
    P(e | Theta) ** w_still; a model without a frame weight uses the still weight for both."""
    apex = dict(zip(MEASURE_KEYS, apex_values(model, "happiness")))
    lik = model.compiled.likelihood(model.discretize(apex))
    for w_frame in (None, 0.05):  # the BN alone (a still's direct reading: tests/model/test_direct_reading.py)
        m = model.replace(frame_evidence_weight=w_frame, stay=0.0, direct_reading=None)
        w = m.evidence_weight if w_frame is None else w_frame
        want = (lik / lik.max()) ** w
        np.testing.assert_allclose(ExpressionFilter(m).update(apex), want / want.sum(), rtol=1e-12)
        still = (lik / lik.max()) ** m.evidence_weight
        np.testing.assert_allclose(ExpressionFilter(m).classify(apex), still / still.sum(), rtol=1e-12)


def test_a_model_file_without_the_new_transition_fields_still_loads(model, tmp_path):
    import json

    from protocol.model import ExpressionModel
    from protocol.model.model import JSON_NAME

    model.save(tmp_path)
    meta = json.loads((tmp_path / JSON_NAME).read_text())
    meta["transition"] = {"model": "stay_or_relax_to_uniform", "stay": 0.9, "doc": "as written before"}
    meta.pop("synthesis", None)
    (tmp_path / JSON_NAME).write_text(json.dumps(meta))
    old = ExpressionModel.load(tmp_path)
    assert old.transition.fps == 30.0 and old.transition.evidence_weight is None and old.synthesis_gain is None
    assert old.transition.stay_over(2 / 30) == pytest.approx(0.81)
