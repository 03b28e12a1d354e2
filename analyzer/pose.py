"""Head pose the paper's way (Sec. IV-C, Eqs. 2-5): weak perspective from a 3D face shape model.

Pure numpy, no I/O.  Shapes: landmarks are (478, 2) or (478, 3) float64 arrays.

Image points are taken in an "up" image frame: u to the image right, v *up* (pixels, the
row axis flipped), so that a frontal face gives M ~ scale * [[1, 0, 0], [0, 1, 0]] against
the face frame of `protocol.vocabulary` (x face's left = image right, y up, z forward).

1. `fit_weak_perspective` (Eq. 3): M (2x3) by least squares on the control points,
   both sides centred on the control points' centroids.
2. `pose_from_projection`: the nearest scaled rotation rows (the polar factor of M), scale lambda,
   third row by the cross product, and yaw/pitch/roll in the shared convention of
   `protocol.pose_convention`.
3. `remove_pose` (Eq. 4): every feature point's pose-free (x, y) in the face frame, with
   the depth z taken from the shape model.
4. `calibrate_shape`: the 3D-FSM calibrated on a neutral face: x, y from the detected
   points (pose removed), depth kept from the generic model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.feature_points import POSE_CONTROL_POINTS, landmark
from protocol.pose_convention import angles_from_rotation

CONTROL_LANDMARKS = np.array([landmark(p) for p in POSE_CONTROL_POINTS], dtype=np.intp)
_UP_FORWARD = np.array([1.0, -1.0, -1.0])  # pixels (u right, v down, z away) -> u right, v up, z toward


@dataclass(frozen=True)
class Pose:
    """One frame's head pose.

    M: (2, 3) the least-squares weak-perspective matrix of Eq. 2/3 (pixels per model unit).
    rotation: (3, 3) face frame -> camera frame, R = Ry(yaw) Rx(pitch) Rz(roll).
    scale: lambda, pixels per model unit.
    image_centroid: (2,) u0, v0 of the control points ("up" image frame).
    model_centroid: (3,) x0, y0, z0 of the control points in the shape model.
    yaw, pitch, roll: degrees, `protocol.pose_convention`.
    residual: RMS reprojection error of the control points, in model units (scale-free).
    """

    M: np.ndarray
    rotation: np.ndarray
    scale: float
    image_centroid: np.ndarray
    model_centroid: np.ndarray
    yaw: float
    pitch: float
    roll: float
    residual: float

    @property
    def angles(self) -> tuple[float, float, float]:
        return self.yaw, self.pitch, self.roll

    @property
    def projection(self) -> np.ndarray:
        """(2, 3) the scaled-rotation projection lambda * R[:2], the pose Eq. 4 removes."""
        return self.scale * self.rotation[:2]


def to_up_frame(landmarks_px: np.ndarray) -> np.ndarray:
    """(N, >=2) pixel coordinates with v down -> (N, 2) with v up."""
    out = np.empty((landmarks_px.shape[0], 2))
    out[:, 0] = landmarks_px[:, 0]
    out[:, 1] = -landmarks_px[:, 1]
    return out


def fit_weak_perspective(image_pts: np.ndarray, model_pts: np.ndarray,
                         weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 3 by (weighted) least squares.

    image_pts: (K, 2) "up"-frame points; model_pts: (K, 3) the same points on the shape model.
    Returns (M (2, 3), u0 (2,), x0 (3,)).
    """
    if weights is None:  # equal weights: plain centroids, and no weighting (it would scale both sides alike)
        u0, x0 = image_pts.mean(axis=0), model_pts.mean(axis=0)
        A, B = model_pts - x0, image_pts - u0  # (K, 3), (K, 2)
    else:
        w = np.asarray(weights, float)
        w = w / w.sum()
        u0, x0 = w @ image_pts, w @ model_pts
        sw = np.sqrt(w)[:, None]
        A, B = (model_pts - x0) * sw, (image_pts - u0) * sw
    # A @ M.T = B by its normal equations: a 3x3 system (the model's points span 3D, cond(A^T A) ~ 10-100),
    # the same M as lstsq's SVD to 2e-15 at two thirds of its cost (26 against 39 us here).
    Mt = np.linalg.solve(A.T @ A, A.T @ B)
    return Mt.T, u0, x0


def pose_from_projection(M: np.ndarray) -> tuple[np.ndarray, float]:
    """Nearest scaled rotation to M: (R (3, 3), lambda).

    The paper asks m1, m2 to be orthogonal and of equal length; the closest pair of orthonormal
    rows is M's polar factor (G^-1/2 M, G = M M^T) and lambda the mean singular value.  In closed
    form for a 2x2 G (a, b, c; d = sqrt(det G) = s1 s2, t = sqrt(tr G + 2 d) = s1 + s2):
    G^-1/2 = adj(G + d I) / (d t), lambda = t / 2.  The SVD gives the same to 2e-15 at 15 times the
    cost, and serves a degenerate M (a face seen edge-on).
    """
    (m00, m01, m02), (m10, m11, m12) = M.tolist()
    a, b, c = m00 * m00 + m01 * m01 + m02 * m02, m00 * m10 + m01 * m11 + m02 * m12, m10 * m10 + m11 * m11 + m12 * m12
    d = math.sqrt(max(a * c - b * b, 0.0))
    if d <= 1e-9 * (a + c):
        U, s, Vt = np.linalg.svd(M, full_matrices=False)
        r0, r1 = (U @ Vt).tolist()
        scale = float(s.mean())
    else:
        t = math.sqrt(a + c + 2.0 * d)
        k = 1.0 / (d * t)
        r0 = [((c + d) * x0 - b * x1) * k for x0, x1 in zip((m00, m01, m02), (m10, m11, m12))]
        r1 = [((a + d) * x1 - b * x0) * k for x0, x1 in zip((m00, m01, m02), (m10, m11, m12))]
        scale = 0.5 * t
    r2 = [r0[1] * r1[2] - r0[2] * r1[1], r0[2] * r1[0] - r0[0] * r1[2], r0[0] * r1[1] - r0[1] * r1[0]]
    return np.array([r0, r1, r2]), scale


def estimate_pose(image_pts: np.ndarray, shape_model: np.ndarray, control: np.ndarray,
                  weights: np.ndarray | None = None) -> Pose:
    """Pose of one frame from its "up"-frame landmarks (N, 2) and the shape model (N, 3),
    fitted on the landmarks ``control`` (see `control_set`)."""
    img = image_pts[control]
    mdl = shape_model[control]
    M, u0, x0 = fit_weak_perspective(img, mdl, weights)
    R, scale = pose_from_projection(M)
    yaw, pitch, roll = angles_from_rotation(R)
    reproj = (mdl - x0) @ (scale * R[:2]).T + u0
    residual = math.sqrt(float(np.square(reproj - img).sum()) / len(img)) / max(scale, 1e-12)  # RMS over points
    return Pose(M, R, scale, u0, x0, yaw, pitch, roll, residual)


def remove_pose(image_pts: np.ndarray, shape_model: np.ndarray, pose: Pose,
                out: np.ndarray | None = None) -> np.ndarray:
    """Eq. 4 for every point: (N, 3) pose-free points in the face frame (model units).

    x, y come from the image through the inverse of the 2x2 part of the projection; z is
    the shape model's depth (the paper's generic depth), which Eq. 4 needs to undo the
    out-of-plane part m13, m23.
    """
    P = pose.projection
    (p00, p01), (p10, p11) = P[:, :2].tolist()
    inv = np.array([[p11, -p01], [-p10, p00]]) / (p00 * p11 - p01 * p10)  # (2, 2), Eq. 5
    if out is None:
        out = np.empty((len(image_pts), 3))
    dz = shape_model[:, 2] - pose.model_centroid[2]
    # (x - x0, y - y0) = M22^-1 (u - u0) - M22^-1 m3 (z - z0), all points at once.
    out[:, :2] = (image_pts - pose.image_centroid) @ inv.T - np.outer(dz, inv @ P[:, 2])
    out[:, :2] += pose.model_centroid[:2]
    out[:, 2] = shape_model[:, 2]
    return out


def calibrate_shape(neutral_up_pts: np.ndarray, generic_shape: np.ndarray, control: np.ndarray,
                    weights: np.ndarray | None = None) -> np.ndarray:
    """The 3D-FSM calibrated on a neutral face (Sec. IV-C).

    x, y of every point from the detected neutral face (its pose removed with the generic
    model, Eq. 4, so a slightly turned neutral face still calibrates), depth preserved
    from the generic model.  The result is in the generic model's units (cm).
    """
    pose = estimate_pose(neutral_up_pts, generic_shape, control, weights)
    return remove_pose(neutral_up_pts, generic_shape, pose)


def depth_pose_free(landmarks_3d_px: np.ndarray, pose: Pose) -> np.ndarray:
    """The depth (face-frame z, model units) of the landmarker's own 3D points rotated into the face
    frame: (N,).

    landmarks_3d_px: (N, 3) in pixels, u right, v down, z as MediaPipe gives it (scaled like
    x, smaller = nearer the camera).  Used only for the z-axis FAPs (16/17, push lips forward),
    which Eq. 4 cannot see.
    """
    centred = landmarks_3d_px - landmarks_3d_px.mean(axis=0)
    # In the face frame (x, -v, -z) @ R / scale, of which z is the third column of R (R^T on row vectors).
    return centred @ (pose.rotation[:, 2] * _UP_FORWARD) / pose.scale


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Geodesic angle between two rotations, degrees."""
    c = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def face_frame_points(pixels: np.ndarray, shape_model: np.ndarray, control: np.ndarray,
                      weights: np.ndarray | None = None) -> tuple[Pose, np.ndarray]:
    """One frame's pose and its (N, 3) pose-free points, the input of every FAP measure.

    pixels: (N, 3) the landmarker's points in pixels (v down).  x, y are Eq. 4's; z is the
    landmarker's own depth rotated into the face frame (for the forward-moving FAPs 16/17).
    """
    up = to_up_frame(pixels)
    pose = estimate_pose(up, shape_model, control, weights)
    points = remove_pose(up, shape_model, pose)
    points[:, 2] = depth_pose_free(pixels, pose)
    return pose, points


POSE_POINT_SETS = ("paper", "procrustes")
# The analyzer's pose control points wherever none are named (``--pose-points``, `FrameMeasurer`,
# the neutral face): 1.9 deg pitch error against the landmarker's matrix on video_dev vs 5.0 for
# the paper's seven (`lab.evaluate_pose`).
DEFAULT_POSE_POINTS = "procrustes"


def control_set(name: str = DEFAULT_POSE_POINTS) -> tuple[np.ndarray, np.ndarray | None]:
    """(landmark indices, weights or None) of a named control-point set.

    "paper": the seven rigid points of Sec. IV-C (`POSE_CONTROL_POINTS`), equal weights.
    "procrustes": the landmarker's own rigid set (the 33 landmarks its geometry pipeline
    fits, `CanonicalFace.procrustes_weights` > 0), equal weights: with the bundle's
    weights the pitch came out 5-6 degrees further from the landmarker's matrix on
    video_dev and the AFLW sample.  It agrees better with the landmarker's own head
    transform (see `lab.evaluate_pose`) and is the analyzer's default, `DEFAULT_POSE_POINTS`.
    """
    if name == "paper":
        return CONTROL_LANDMARKS, None
    if name == "procrustes":
        from protocol.canonical_face import load_canonical_face

        return np.nonzero(load_canonical_face().procrustes_weights)[0], None
    raise ValueError(f"unknown pose point set {name!r}; choose from {', '.join(POSE_POINT_SETS)}")
