"""The one head-pose convention shared by the analyzer and the synthesizer.

No I/O, standard library only.  Angles are in degrees.

Frame: the face frame of `protocol.vocabulary` — x toward the face's own left,
y up, z forward (out of the face, toward the camera for a frontal face).  It is
right-handed: x × y = z.  A camera looking at a frontal face sees +x on the
image's right, +y up.

Angles are right-handed rotations about the face-frame axes, positive
counter-clockwise when looking down the axis toward the origin:

* yaw   (pan ω)   about +y: yaw > 0 turns the nose toward the face's own left
  (the image's right for the camera facing it).
* pitch (tilt φ)  about +x: pitch > 0 tilts the nose down (a nod, chin toward chest).
* roll  (swing κ) about +z: roll > 0 tips the top of the head toward the face's own
  right shoulder, which the facing camera sees as a counter-clockwise turn.

Composition (column vectors, ``v_rotated = R @ v_frontal``)::

    R = Ry(yaw) @ Rx(pitch) @ Rz(roll)

i.e. the neck first pans about the vertical, then the head nods about its own
left axis, then it swings about its own nose axis.  With this order yaw and
pitch are the azimuth and elevation of the face normal ``R @ (0, 0, 1) =
(cos φ sin ω, -sin φ, cos φ cos ω)``, and roll is the turn about that normal.
`angles_from_rotation` inverts `rotation_matrix` for |pitch| < 90°; at exactly
±90° (gimbal lock) it reports roll = 0 and puts the whole turn into yaw.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["Matrix3", "rotation_matrix", "angles_from_rotation", "face_normal"]

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def _matmul(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]]) -> Matrix3:
    return tuple(  # type: ignore[return-value]
        tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)) for i in range(3))


def rotation_matrix(yaw: float, pitch: float, roll: float) -> Matrix3:
    """R = Ry(yaw) @ Rx(pitch) @ Rz(roll), angles in degrees, as 3 row tuples."""
    cy, sy = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    cp, sp = math.cos(math.radians(pitch)), math.sin(math.radians(pitch))
    cr, sr = math.cos(math.radians(roll)), math.sin(math.radians(roll))
    ry = ((cy, 0.0, sy), (0.0, 1.0, 0.0), (-sy, 0.0, cy))
    rx = ((1.0, 0.0, 0.0), (0.0, cp, -sp), (0.0, sp, cp))
    rz = ((cr, -sr, 0.0), (sr, cr, 0.0), (0.0, 0.0, 1.0))
    return _matmul(ry, _matmul(rx, rz))


def angles_from_rotation(r: Sequence[Sequence[float]]) -> tuple[float, float, float]:
    """(yaw, pitch, roll) in degrees of a rotation matrix built as `rotation_matrix` builds it.

    ``r`` is any 3x3 row-major nested sequence (tuples, lists, a numpy array).
    Yaw and roll are in (-180, 180], pitch in [-90, 90].
    """
    # From R = Ry Rx Rz: R[1][2] = -sin(pitch), R[0][2] / R[2][2] = tan(yaw),
    # R[1][0] / R[1][1] = tan(roll).
    sin_pitch = max(-1.0, min(1.0, -float(r[1][2])))
    pitch = math.degrees(math.asin(sin_pitch))
    cos_pitch = math.hypot(float(r[1][0]), float(r[1][1]))
    if cos_pitch > 1e-9:
        yaw = math.degrees(math.atan2(float(r[0][2]), float(r[2][2])))
        roll = math.degrees(math.atan2(float(r[1][0]), float(r[1][1])))
    else:  # gimbal lock: yaw and roll turn about the same axis; call it all yaw
        yaw = math.degrees(math.atan2(-float(r[2][0]), float(r[0][0])))
        roll = 0.0
    return yaw, pitch, roll


def face_normal(yaw: float, pitch: float) -> tuple[float, float, float]:
    """Unit vector the face looks along, R @ (0, 0, 1); roll does not move it."""
    cy, sy = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    cp, sp = math.cos(math.radians(pitch)), math.sin(math.radians(pitch))
    return (cp * sy, -sp, cp * cy)
