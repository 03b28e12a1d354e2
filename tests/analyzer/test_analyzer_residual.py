"""The analysis end of the residual layer: gaze from the irises, the layer's bytes per frame."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from analyzer.fapu import generic_neutral
from analyzer.pose import CONTROL_LANDMARKS, estimate_pose
from analyzer.residual import EYEBALL_RADIUS_RATIO, EyeballMeter, ResidualEncoder, signed_faps
from protocol.canonical_face import load_canonical_face
from protocol.feature_points import landmark
from protocol.frame import encode_frame
from protocol.model import FapSynthesizer, load_default_model
from protocol.residual import layout_channels

NEUTRAL = generic_neutral()
SHAPE = load_canonical_face().vertices
FRONTAL = estimate_pose(SHAPE[:, :2] * 10.0, SHAPE, CONTROL_LANDMARKS)
LEFT_IRIS = [landmark("3.5"), *range(474, 478)]  # the left iris: its centre and ring
RIGHT_IRIS = [landmark("3.6"), *range(469, 473)]


def eye_width(outer: str, inner: str) -> float:
    return float(np.linalg.norm(SHAPE[landmark(outer), :2] - SHAPE[landmark(inner), :2]))


def looking(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """The neutral face with both irises moved as eyes turned by these angles would move them."""
    points = NEUTRAL.points.copy()
    for iris, (outer, inner) in ((LEFT_IRIS, ("3.7", "3.11")), (RIGHT_IRIS, ("3.8", "3.12"))):
        radius = EYEBALL_RADIUS_RATIO * eye_width(outer, inner)
        points[iris, 0] += radius * math.sin(math.radians(yaw_deg))
        points[iris, 1] -= radius * math.sin(math.radians(pitch_deg))
    return points


@pytest.mark.parametrize("yaw, pitch", [(0, 0), (20, 0), (-15, 10), (5, -25)])
def test_gaze_is_the_eyeballs_turn_in_angular_units_with_the_mpeg4_signs(yaw, pitch):
    got = EyeballMeter(NEUTRAL).measure(looking(yaw, pitch), FRONTAL)
    au = 1e-5
    for fap in (23, 24):  # + toward the face's own left
        assert got[fap] * au == pytest.approx(math.radians(yaw), abs=1e-9)
    for fap in (25, 26):  # + down
        assert got[fap] * au == pytest.approx(math.radians(pitch), abs=1e-9)


def test_gaze_is_missing_where_the_iris_cannot_be_seen():
    meter = EyeballMeter(NEUTRAL)
    points = looking(10, 0)
    top, bottom = landmark("3.1"), landmark("3.3")
    points[top, 1] = points[bottom, 1] + 0.3 * (NEUTRAL.points[top, 1] - NEUTRAL.points[bottom, 1])  # left eye shut
    got = meter.measure(points, FRONTAL)
    assert got[23] is None and got[25] is None and got[24] is not None
    in_frame = np.ones(len(points), bool)
    in_frame[landmark("3.6")] = False
    assert meter.measure(looking(10, 0), FRONTAL, in_frame)[24] is None
    turned = dataclasses.replace(FRONTAL, yaw=50.0)  # the face's left side turned away from the camera
    far = meter.measure(looking(10, 0), turned)
    assert far[23] is None and far[24] is not None


def test_the_encoder_sends_jaw_lids_and_gaze_and_holds_the_gaze_through_a_blink():
    synth = FapSynthesizer(load_default_model())
    encoder = ResidualEncoder(synth)
    nine = encode_frame([0.3, 0.1, 0.1, 0.1, 0.1, 0.3], 0, 0, 0)
    open_eyes = {3: 412.0, 19: 40.0, 20: 48.0, 23: 17453.0, 24: 15000.0, 25: -3000.0, 26: -3500.0, 31: 20.0}
    first = encoder.encode(open_eyes, nine).values
    assert first[:5] == (410.0, 40.0, 48.0, 16000.0, -3072.0)  # quantised: 10 MNS, 8 IRISD, 640 / 512 AU steps
    blink = {**open_eyes, 19: 1100.0, 20: 1090.0, 23: None, 24: None, 25: None, 26: None}
    during = encoder.encode(blink, nine).values
    assert during[1:3] == (1104.0, 1088.0) and during[3:5] == first[3:5]  # the eyes stay where they looked
    lost = encoder.encode(None, nine).values  # no face: the jaw and lids are not known, the gaze is held
    assert lost[:3] == (None, None, None) and lost[3:5] == first[3:5] and lost[5:] == (None, None)
    encoder.reset()
    assert encoder.encode(None, nine).values[3:5] == (None, None)
    assert len(encoder.encode(open_eyes, nine).encode()) == len(layout_channels(1))


def test_signed_faps_are_the_base_measures_and_the_eyeballs():
    got = signed_faps({"5": -30.0, "5_": 30.0, "19": None}, {23: 100.0})
    assert got == {5: -30.0, 19: None, 23: 100.0}
    assert signed_faps(None, {23: 1.0}) is None
