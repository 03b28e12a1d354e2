"""lab.model.direct_video: its filter is the analyzer's without the third weight, and the weights it fits follow the data."""

import numpy as np

from lab.model.direct_video import frame_readings, run
from protocol.model import ExpressionFilter
from protocol.model.structure import MEASURE_KEYS
from protocol.model.transition import Transition
from tests.model.test_dynamics import apex_values


def _frames(model, n=12):
    ramp = np.linspace(0.0, 1.0, n)[:, None] * apex_values(model, "surprise")[None]
    ramp[5] = np.nan  # a frame without a face: prediction only
    return ramp, np.arange(n) / 30.0


def test_without_the_reading_it_is_the_analyzers_filter(model):
    values, times = _frames(model)
    want = ExpressionFilter(model, transition=Transition(0.7, model.transition.fps, 0.2)).run(values, times)
    got = run(frame_readings(model, values), times, model.transition.fps, 0.7, 0.2, 0.0)
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_the_reading_moves_the_frames_its_exponent_lets_it(model):
    values, times = _frames(model)
    readings = frame_readings(model, values)
    alone = run(readings, times, model.transition.fps, 0.7, 0.2, 0.0)
    both = run(readings, times, model.transition.fps, 0.7, 0.2, 1.0)
    q = np.exp(model.direct_reading.log_evidence(values[-1:]))[0]
    top = int(np.argmax(q))
    assert both[-1, top] > alone[-1, top] and both.shape == (len(values), 6)
    np.testing.assert_allclose(both[5], 0.7 * both[4] + 0.3 / 6)  # no face: the reading adds nothing
    assert len(MEASURE_KEYS) == values.shape[1]
