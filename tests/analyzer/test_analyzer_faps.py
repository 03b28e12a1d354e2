"""FAP measures: a known displacement gives the right sign and size in FAPU; unreliable -> None."""

import numpy as np
import pytest

from protocol.canonical_face import load_canonical_face
from analyzer.fapu import fapus_from_points, generic_neutral
from analyzer.faps import FapExtractor, ReliabilityLimits
from analyzer.pose import CONTROL_LANDMARKS, estimate_pose, to_up_frame
from protocol.facs import EXTRA_KEYS, EXTRA_MEASURES, MEASURED_KEYS, MEASURES
from protocol.feature_points import landmark
from protocol.pose_convention import rotation_matrix
from protocol.vocabulary import AXIS_INDEX, FAPU_DIVISOR

NEUTRAL = generic_neutral()
SHAPE = load_canonical_face().vertices


def frontal_pose():
    return estimate_pose(SHAPE[:, :2] * 10.0, SHAPE, CONTROL_LANDMARKS)


def test_fapus_are_table_ii_distances():
    f = fapus_from_points(SHAPE)
    es = abs(SHAPE[landmark("3.5"), 0] - SHAPE[landmark("3.6"), 0])
    mw = abs(SHAPE[landmark("8.3"), 0] - SHAPE[landmark("8.4"), 0])
    assert f["ES"] == pytest.approx(es / FAPU_DIVISOR)
    assert f["MW"] == pytest.approx(mw / FAPU_DIVISOR)
    assert all(f[k] > 0 for k in ("IRISD", "ES", "ENS", "MNS", "MW"))


def test_neutral_face_measures_zero():
    ex = FapExtractor(NEUTRAL)
    values = ex.measure(NEUTRAL.points, frontal_pose())
    assert set(values) == set(MEASURED_KEYS)
    assert all(abs(v) < 1e-9 for v in values.values())


@pytest.mark.parametrize("key", MEASURED_KEYS)
def test_each_measure_sign_and_size(key):
    """Move the measure's point 0.1 FAPU-distance along its positive direction: +100 FAPU."""
    m = MEASURES[key]
    fapu = NEUTRAL.fapus[m.fapu]
    points = NEUTRAL.points.copy()
    points[landmark(m.point), AXIS_INDEX[m.axis]] += m.sign * 100 * fapu
    values = FapExtractor(NEUTRAL).measure(points, frontal_pose())
    assert values[key] == pytest.approx(100.0)
    opposite = key[:-1] if key.endswith("_") else key + "_"
    if opposite in values:
        assert values[opposite] == pytest.approx(-100.0)


@pytest.mark.parametrize("key", EXTRA_KEYS)
def test_each_extra_measure_sign_and_size_and_no_other_moves(key):
    """The measures only the direct reading reads follow the same convention, each on its own point."""
    m = EXTRA_MEASURES[key]
    points = NEUTRAL.points.copy()
    points[landmark(m.point), AXIS_INDEX[m.axis]] += m.sign * 100 * NEUTRAL.fapus[m.fapu]
    ex = FapExtractor(NEUTRAL, keys=EXTRA_KEYS)
    assert ex.measure(NEUTRAL.points, frontal_pose()) == pytest.approx({k: 0.0 for k in EXTRA_KEYS}, abs=1e-9)
    values = ex.measure(points, frontal_pose())
    assert values[key] == pytest.approx(100.0)
    moved = {k for k, v in values.items() if abs(v) > 1e-6}
    assert moved == {k for k in EXTRA_KEYS if EXTRA_MEASURES[k].point == m.point and EXTRA_MEASURES[k].axis == m.axis}


def test_lowering_the_lower_lip_opens_the_jaw_and_lowers_the_midlip():
    points = NEUTRAL.points.copy()
    points[landmark("8.2"), 1] -= 50 * NEUTRAL.fapus["MNS"]
    v = FapExtractor(NEUTRAL).measure(points, frontal_pose())
    assert v["3"] == pytest.approx(50) and v["5_"] == pytest.approx(50) and v["5"] == pytest.approx(-50)
    assert v["31"] == pytest.approx(0)


def test_out_of_frame_points_are_missing_not_zero():
    in_frame = np.ones(478, dtype=bool)
    in_frame[landmark("4.1")] = False  # left inner brow outside the image
    v = FapExtractor(NEUTRAL).measure(NEUTRAL.points, frontal_pose(), in_frame)
    for key in ("31", "31_", "37"):
        assert v[key] is None
    assert v["32"] == pytest.approx(0) and v["3"] == pytest.approx(0)


def turned(yaw):
    R = np.array(rotation_matrix(yaw, 0, 0))
    return estimate_pose(10.0 * (SHAPE @ R.T)[:, :2], SHAPE, CONTROL_LANDMARKS)


def test_far_side_is_missing_beyond_the_side_limit():
    limits = ReliabilityLimits(side_limit_deg=40, max_pose_deg=60)
    ex = FapExtractor(NEUTRAL, limits)
    v = ex.measure(NEUTRAL.points, turned(50))  # nose toward the face's left: left side hidden
    assert v["31"] is None and v["53"] is None and v["19"] is None
    assert v["32"] is not None and v["54"] is not None and v["3"] is not None
    v = ex.measure(NEUTRAL.points, turned(-50))
    assert v["32"] is None and v["54"] is None and v["31"] is not None
    v = ex.measure(NEUTRAL.points, turned(30))
    assert all(x is not None for x in v.values())


def test_everything_missing_beyond_the_pose_limit():
    v = FapExtractor(NEUTRAL, ReliabilityLimits(max_pose_deg=55)).measure(NEUTRAL.points, turned(70))
    assert all(x is None for x in v.values())
