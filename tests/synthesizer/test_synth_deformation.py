"""FAP animation tables: every used FAP moves its feature point along its MPEG-4 direction by
amplitude x this model's FAPU, and the regions stay where they belong."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.vocabulary import FAPS
from synthesizer.deformation import SQUEEZE_KNEES, USED_FAPS, fap_direction
from synthesizer.pipeline import FaceAnimator, default_rig


@pytest.fixture(scope="module")
def rig():
    return default_rig()


def _moved(rig, fap, amplitude, point=None):
    face = rig.model
    i = face.feature_vertices[point or FAPS[fap].feature_point]
    return rig.deform({fap: amplitude})[i] - face.vertices[i]


def test_the_model_animates_the_24_faps_of_the_expression_model(rig):
    assert USED_FAPS == (3, 4, 5, 16, 17, 18, 19, 20, 21, 22, 31, 32, 35, 36, 37, 38, 41, 42, 53, 54, 59, 60, 61, 62)
    assert rig.B.shape == (3 * rig.model.n_vertices, len(rig._col_fap))


@pytest.mark.parametrize("fap", USED_FAPS)
def test_positive_amplitude_moves_the_feature_point_along_its_direction_by_amplitude_fapu(rig, fap):
    amplitude = 60.0 if fap in (37, 38) else 200.0  # inside the squeeze table's linear piece
    assert amplitude <= SQUEEZE_KNEES[0] or fap not in (37, 38)
    unit = rig.model.fapu[FAPS[fap].fapu]
    d = fap_direction(fap)
    moved = _moved(rig, fap, amplitude)
    along = moved @ d
    assert along == pytest.approx(amplitude * unit, rel=0.02), (fap, moved)
    # Off-axis motion only where the table curves on purpose (lids over the eyeball, corners
    # wrapping around the face, cheeks bulging, the jaw's arc), and never larger than the motion.
    assert np.linalg.norm(moved - along * d) <= 1.5 * abs(along)
    if FAPS[fap].bidirectional:
        back = _moved(rig, fap, -amplitude) @ d
        assert back == pytest.approx(-amplitude * unit, rel=0.02)
    else:
        assert np.allclose(_moved(rig, fap, -amplitude), 0.0)  # unidirectional: negative values do nothing


def test_zero_faps_give_the_neutral_face(rig):
    assert np.array_equal(rig.deform({}), rig.model.vertices)
    assert np.allclose(rig.deform({f: 0.0 for f in USED_FAPS}), rig.model.vertices)


def test_jaw_opens_the_mouth_without_moving_the_upper_lip(rig):
    face = rig.model
    v = rig.deform({3: 800.0})
    lower, upper, chin = (face.feature_vertices[p] for p in ("2.3", "2.2", "2.1"))
    assert v[chin, 1] - face.vertices[chin, 1] == pytest.approx(-800 * face.fapu["MNS"], rel=0.02)
    assert v[lower, 1] < face.vertices[lower, 1] - 0.5 * 800 * face.fapu["MNS"] * 0.5
    assert abs(v[upper, 1] - face.vertices[upper, 1]) < 0.02
    jaw_plate = face.cavity_jaw
    assert (v[jaw_plate, 1] < face.vertices[jaw_plate, 1]).all()  # the lower teeth go with the jaw
    assert np.allclose(v[face.cavity_back], face.vertices[face.cavity_back])


def test_eyelids_close_and_the_other_lid_stays(rig):
    face = rig.model
    v = rig.deform({19: 1024.0})  # left upper lid fully down
    top, bottom = face.feature_vertices["3.1"], face.feature_vertices["3.3"]
    assert v[top, 1] == pytest.approx(face.vertices[bottom, 1], abs=0.01)
    assert np.allclose(v[bottom], face.vertices[bottom])
    right_top = face.feature_vertices["3.2"]
    assert np.allclose(v[right_top], face.vertices[right_top])  # left and right are separate


def test_lip_faps_keep_upper_and_lower_lip_apart(rig):
    face = rig.model
    up = rig.deform({4: 300.0})
    low = face.feature_vertices["2.3"]
    assert abs(up[low, 1] - face.vertices[low, 1]) < 0.02
    down = rig.deform({5: 300.0})
    top = face.feature_vertices["2.2"]
    assert abs(down[top, 1] - face.vertices[top, 1]) < 0.02


def test_left_faps_leave_the_right_half_alone(rig):
    face = rig.model
    for left, point in ((31, "4.2"), (59, "8.4"), (41, "5.4"), (61, "9.2"), (21, "3.4")):
        v = rig.deform({left: 300.0})
        i = face.feature_vertices[point]
        assert np.linalg.norm(v[i] - face.vertices[i]) < 1e-6, (left, point)


def test_deformation_is_one_sparse_product_and_linear_inside_a_piece(rig):
    f1, f2 = {53: 100.0, 59: 50.0}, {53: 40.0, 3: 300.0}
    both = {53: 140.0, 59: 50.0, 3: 300.0}
    neutral = rig.model.vertices
    assert np.allclose(rig.deform(both) - neutral, (rig.deform(f1) - neutral) + (rig.deform(f2) - neutral))
    vec = np.zeros(len(rig.faps))  # the array form is in the rig's FAP order
    vec[rig.faps.index(53)] = 100.0
    assert np.allclose(rig.deform(vec), rig.deform({53: 100.0}))


def test_head_rotation_turns_eyes_and_face_together():
    animator = FaceAnimator()
    face = animator.face
    frontal, _ = animator.pose({}, 0, 0, 0)
    turned, normals = animator.pose({}, 30, 0, 0)
    nose = face.feature_vertices["9.3"]
    assert turned[nose, 0] > frontal[nose, 0] + 1.0  # yaw > 0: the nose toward the face's left (+x)
    pupil = face.feature_vertices["3.5"]
    eye = face.eyes[0]
    gaze = turned[pupil] - (eye.centre - face.head_centre) @ np.asarray(
        __import__("protocol.pose_convention", fromlist=["rotation_matrix"]).rotation_matrix(30, 0, 0)).T \
        - face.head_centre
    assert gaze @ np.array([np.sin(np.radians(30)), 0, np.cos(np.radians(30))]) == pytest.approx(eye.radius, rel=1e-3)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-4)
    down, _ = animator.pose({}, 0, 20, 0)
    assert down[nose, 1] < frontal[nose, 1]  # pitch > 0: nose down
