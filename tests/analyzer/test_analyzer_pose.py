"""The paper's pose (Eqs. 2-5) on synthetic faces: known rotation in, same rotation out."""

import numpy as np
import pytest

from protocol.canonical_face import N_LANDMARKS, load_canonical_face
from analyzer.pose import (CONTROL_LANDMARKS, calibrate_shape, estimate_pose, face_frame_points, pose_from_projection,
                           remove_pose, rotation_angle_deg, to_up_frame)
from protocol.pose_convention import rotation_matrix

SHAPE = load_canonical_face().vertices


def project(shape, yaw, pitch, roll, scale=11.0, shift=(320.0, -240.0)):
    """Weak perspective: rotate, scale, drop depth ("up" image frame)."""
    R = np.array(rotation_matrix(yaw, pitch, roll))
    return scale * (shape @ R.T)[:, :2] + np.array(shift), R


def test_canonical_face_is_the_tracker_frame():
    face = load_canonical_face()
    assert face.vertices.shape == (N_LANDMARKS, 3)
    assert face.triangles.shape[1] == 3 and face.triangles.max() < 468
    v = face.vertices
    assert v[263, 0] > 0 > v[33, 0]  # face's left eye corner on +x
    assert v[10, 1] > v[1, 1] > v[152, 1]  # forehead above nose tip above chin: y up
    assert v[1, 2] > v[234, 2]  # nose tip forward of the cheek edge: z forward
    assert np.count_nonzero(face.procrustes_weights) > 7


ANGLES = [(0, 0, 0), (40, 0, 0), (-40, 0, 0), (0, 40, 0), (0, -40, 0), (0, 0, 40), (25, -30, 15),
          (-35, 20, -25), (40, 40, 0), (-40, -40, 30)]


@pytest.mark.parametrize("yaw,pitch,roll", ANGLES)
def test_recovers_angles_and_scale(yaw, pitch, roll):
    img, R = project(SHAPE, yaw, pitch, roll)
    pose = estimate_pose(img, SHAPE, CONTROL_LANDMARKS)
    assert pose.angles == pytest.approx((yaw, pitch, roll), abs=1e-6)
    assert pose.scale == pytest.approx(11.0)
    assert rotation_angle_deg(pose.rotation, R) < 1e-4  # arccos near 1 loses digits


@pytest.mark.parametrize("yaw,pitch,roll", [(30, 10, -5), (-40, -20, 10), (10, 40, 20)])
def test_noisy_landmarks_stay_within_a_few_degrees(yaw, pitch, roll):
    rng = np.random.default_rng(0)
    img, R = project(SHAPE, yaw, pitch, roll)
    img = img + rng.normal(0, 0.8, img.shape)  # ~0.07 cm of noise on an 11 px/cm face
    pose = estimate_pose(img, SHAPE, CONTROL_LANDMARKS)
    assert rotation_angle_deg(pose.rotation, R) < 5.0  # 7 control points: pitch is the weak axis


@pytest.mark.parametrize("yaw,pitch,roll", ANGLES)
def test_eq4_removes_the_pose(yaw, pitch, roll):
    img, _ = project(SHAPE, yaw, pitch, roll)
    pose = estimate_pose(img, SHAPE, CONTROL_LANDMARKS)
    free = remove_pose(img, SHAPE, pose)
    assert np.abs(free - SHAPE).max() < 1e-9


def test_eq4_keeps_an_expression_displacement():
    moved = SHAPE.copy()
    moved[17, 1] -= 0.5  # lower lip 5 mm down (not a control point)
    img, _ = project(moved, 30, -15, 10)
    pose = estimate_pose(img, SHAPE, CONTROL_LANDMARKS)  # fitted on the neutral model: control points did not move
    free = remove_pose(img, SHAPE, pose)
    assert free[17, 1] - SHAPE[17, 1] == pytest.approx(-0.5, abs=1e-9)
    others = np.delete(np.arange(N_LANDMARKS), 17)
    assert np.abs(free[others] - SHAPE[others]).max() < 1e-9


def test_projection_is_orthonormalised():
    M = np.array([[10.0, 0.3, 1.0], [-0.2, 9.0, 0.5]])
    R, scale = pose_from_projection(M)
    assert R @ R.T == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert 9.0 < scale < 10.1


def test_the_closed_form_polar_factor_is_the_svds():
    """`pose_from_projection`'s closed form gives what the SVD gives (U V^T, the mean singular value)
    over projections of every scale, turn and shear, and a rank-1 M (a face seen edge-on) still gets
    orthonormal rows."""
    rng = np.random.default_rng(0)
    for _ in range(500):
        M = rng.normal(0, 1, (2, 3)) * rng.uniform(0.1, 50)
        U, s, Vt = np.linalg.svd(M, full_matrices=False)
        R, scale = pose_from_projection(M)
        np.testing.assert_allclose(R[:2], U @ Vt, atol=1e-12)
        np.testing.assert_allclose(R[2], np.cross(R[0], R[1]), atol=1e-15)
        assert scale == pytest.approx(s.mean(), rel=1e-12)
    edge_on = np.outer([1.0, 2.0], [3.0, 0.0, 4.0])
    R, scale = pose_from_projection(edge_on)
    assert R @ R.T == pytest.approx(np.eye(3), abs=1e-12) and scale == pytest.approx(np.linalg.norm(edge_on) / 2)


@pytest.mark.parametrize("weighted", [False, True])
def test_the_weak_perspective_fit_is_the_least_squares_solution(weighted):
    from analyzer.pose import fit_weak_perspective

    rng = np.random.default_rng(1)
    img, _ = project(SHAPE, 12, -7, 4)
    img = img[:60] + rng.normal(0, 0.4, (60, 2))
    weights = rng.uniform(0.2, 1.0, 60) if weighted else None
    M, u0, x0 = fit_weak_perspective(img, SHAPE[:60], weights)
    w = np.full(60, 1 / 60) if weights is None else weights / weights.sum()
    np.testing.assert_allclose(u0, w @ img)
    np.testing.assert_allclose(x0, w @ SHAPE[:60])
    sw = np.sqrt(w)[:, None]
    expected, *_ = np.linalg.lstsq((SHAPE[:60] - x0) * sw, (img - u0) * sw, rcond=None)
    np.testing.assert_allclose(M, expected.T, rtol=1e-12, atol=1e-12)


def test_calibration_keeps_depth_and_takes_xy_from_the_image():
    person = SHAPE.copy()
    person[:, 0] *= 1.1  # a wider face than the generic one
    img, _ = project(person, 0, 0, 0)
    calibrated = calibrate_shape(img * np.array([1, 1]), SHAPE, CONTROL_LANDMARKS)
    assert np.allclose(calibrated[:, 2], SHAPE[:, 2])
    width = calibrated[263, 0] - calibrated[33, 0]
    assert width == pytest.approx((SHAPE[263, 0] - SHAPE[33, 0]) * 1.1, rel=0.05)


def test_face_frame_points_use_the_landmarker_depth():
    yaw, pitch, roll = 20, -10, 5
    R = np.array(rotation_matrix(yaw, pitch, roll))
    cam = 11.0 * SHAPE @ R.T  # camera frame: x right, y up, z toward the camera
    pixels = np.column_stack([cam[:, 0] + 320, -(cam[:, 1]) + 240, -cam[:, 2]])  # MediaPipe: v down, z away
    pose, points = face_frame_points(pixels, SHAPE, CONTROL_LANDMARKS)
    assert pose.angles == pytest.approx((yaw, pitch, roll), abs=1e-6)
    dz = points[:, 2] - points[2, 2]
    assert dz == pytest.approx(SHAPE[:, 2] - SHAPE[2, 2], abs=1e-9)
    assert to_up_frame(pixels)[:, 1] == pytest.approx(-pixels[:, 1])


def test_one_default_pose_point_set():
    """The CLI, the daemon's config, the library (`FrameMeasurer`, `control_set`) share one default."""
    from analyzer.cli import build_parser
    from analyzer.daemon import AnalyzerConfig
    from analyzer.pipeline import FrameMeasurer
    from analyzer.pose import DEFAULT_POSE_POINTS, control_set

    assert build_parser().parse_args(["clip.mp4"]).pose_points == DEFAULT_POSE_POINTS
    assert AnalyzerConfig("clip.mp4").pose_points == DEFAULT_POSE_POINTS
    default, _ = control_set(DEFAULT_POSE_POINTS)
    assert np.array_equal(control_set()[0], default)
    assert np.array_equal(FrameMeasurer().control, default)
    assert not np.array_equal(default, CONTROL_LANDMARKS)  # the default really is not the paper's seven
