"""The shared head-pose convention: signs, order, and the angle <-> matrix round trip."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.pose_convention import angles_from_rotation, face_normal, rotation_matrix

FORWARD, UP = (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)


def apply(r, v):
    return tuple(sum(r[i][k] * v[k] for k in range(3)) for i in range(3))


def matmul(a, b):
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)) for i in range(3))


def close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(_flat(a), _flat(b)))


def _flat(m):
    return [x for row in m for x in row] if isinstance(m[0], (tuple, list)) else list(m)


def wrap(angle):
    """Angle difference folded into (-180, 180]."""
    return (angle + 180.0) % 360.0 - 180.0


def test_positive_yaw_turns_the_nose_toward_the_faces_left():
    nose = apply(rotation_matrix(30, 0, 0), FORWARD)
    assert nose[0] > 0 and abs(nose[1]) < 1e-12  # +x is the face's own left


def test_positive_pitch_tilts_the_nose_down():
    nose = apply(rotation_matrix(0, 20, 0), FORWARD)
    assert nose[1] < 0 and abs(nose[0]) < 1e-12


def test_positive_roll_tips_the_head_toward_its_right_shoulder():
    top = apply(rotation_matrix(0, 0, 15), UP)
    assert top[0] < 0 and abs(top[2]) < 1e-12  # -x is the face's own right


def test_order_is_yaw_then_pitch_then_roll():
    composed = matmul(rotation_matrix(40, 0, 0), matmul(rotation_matrix(0, 25, 0), rotation_matrix(0, 0, -10)))
    assert close(rotation_matrix(40, 25, -10), composed)
    # ... and it is not the other order (the test would pass for any order otherwise).
    other = matmul(rotation_matrix(0, 0, -10), matmul(rotation_matrix(0, 25, 0), rotation_matrix(40, 0, 0)))
    assert not close(rotation_matrix(40, 25, -10), other, tol=1e-3)


angles = st.floats(-179.9, 179.9)


@settings(max_examples=300, deadline=None)
@given(angles, st.floats(-89.5, 89.5), angles)
def test_angles_round_trip(yaw, pitch, roll):
    got = angles_from_rotation(rotation_matrix(yaw, pitch, roll))
    assert abs(wrap(got[0] - yaw)) < 1e-6
    assert abs(got[1] - pitch) < 1e-6
    assert abs(wrap(got[2] - roll)) < 1e-6


@settings(max_examples=300, deadline=None)
@given(angles, st.one_of(st.floats(-90, 90), st.sampled_from([90.0, -90.0])), angles)
def test_matrix_round_trip_including_gimbal_lock(yaw, pitch, roll):
    r = rotation_matrix(yaw, pitch, roll)
    assert close(rotation_matrix(*angles_from_rotation(r)), r, tol=1e-6)
    # A proper rotation: R Rᵀ = I.
    rt = tuple(zip(*r))
    assert close(matmul(r, rt), ((1, 0, 0), (0, 1, 0), (0, 0, 1)), tol=1e-12)


@settings(max_examples=100, deadline=None)
@given(angles, st.floats(-90, 90), angles)
def test_face_normal_is_the_rotated_forward_axis(yaw, pitch, roll):
    assert close(face_normal(yaw, pitch), apply(rotation_matrix(yaw, pitch, roll), FORWARD), tol=1e-12)


def test_accepts_lists_and_gimbal_lock_reports_zero_roll():
    r = [list(row) for row in rotation_matrix(10, 90, 5)]
    yaw, pitch, roll = angles_from_rotation(r)
    assert pitch == pytest.approx(90.0) and roll == 0.0 and yaw == pytest.approx(5.0)
    assert math.isfinite(yaw)
