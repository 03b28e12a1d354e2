"""The eyeball: a cap of rings about the gaze axis, coloured sclera, iris and pupil, at two levels.

Rings sit exactly on the pupil and iris edges (round, crisp borders from vertex colours) and
are dense only where the iris is, sparse toward the back (seen only through the lid corners of
a turned head; a small hole at the back pole is never seen): about 900 triangles a ball
instead of a comparable icosphere's 1280.  Small pictures draw a light cap over the same
vertices (`LIGHT_RINGS_DEG`, every other segment: about a fifth of the triangles), because
there the whole eye is a few pixels across and llvmpipe's cost is per triangle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

SCLERA = (0.93, 0.92, 0.89)
IRIS = (0.40, 0.28, 0.16)
PUPIL = (0.03, 0.03, 0.03)
IRIS_ANGLE = np.radians(34.0)  # iris radius as seen from the eyeball centre
PUPIL_ANGLE = np.radians(14.0)
# Rings of the eyeball cap, degrees from the gaze axis: on the pupil (14) and iris (34) edges,
# a pair either side of each edge to keep the colour step sharp, sparse past the iris.
RINGS_DEG = (5.0, 10.0, 13.0, 14.0, 15.5, 21.0, 27.0, 32.0, 34.0, 36.0, 42.0, 55.0, 72.0, 90.0, 112.0,
             137.0, 162.0)
SEGMENTS = 28
# The light cap's rings: the pupil's edge and the iris's step out of it, the limbus (32, darkened,
# and 36, sclera), then what a turned head shows through the lid corners.
LIGHT_RINGS_DEG = (14.0, 15.5, 32.0, 36.0, 55.0, 90.0, 137.0)
LIGHT_STEP = 2  # every other segment around


def eyeball(centre: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """(vertices, faces, light faces, colors, front vertex) of a ball; vertex 0 is the pupil centre."""
    angles = np.radians(RINGS_DEG)
    around = np.linspace(0, 2 * np.pi, SEGMENTS, endpoint=False)
    ring_v = np.stack([np.sin(angles)[:, None] * np.cos(around)[None], np.sin(angles)[:, None] * np.sin(around)[None],
                       np.repeat(np.cos(angles)[:, None], SEGMENTS, axis=1)], axis=-1).reshape(-1, 3)
    v = np.vstack([[0.0, 0.0, 1.0], ring_v])
    faces = _outward(v, _cap_faces(range(len(RINGS_DEG)), 1))
    light = _outward(v, _cap_faces([RINGS_DEG.index(a) for a in LIGHT_RINGS_DEG], LIGHT_STEP))
    return centre + radius * v, faces, light, _colors(np.r_[0.0, np.repeat(angles, SEGMENTS)]), 0


def _cap_faces(rings: Sequence[int], step: int) -> np.ndarray:
    """Triangles over the kept rings (indices into `RINGS_DEG`) and every ``step``-th segment: a fan
    from the pupil centre (vertex 0) to the first ring, then a band between each pair of rings."""
    seg = np.arange(0, SEGMENTS, step)
    nxt = np.roll(seg, -1)
    first = 1 + rings[0] * SEGMENTS
    faces = [np.c_[np.zeros(len(seg), np.int64), first + seg, first + nxt]]
    for r0, r1 in zip(rings, list(rings)[1:]):
        a, b = 1 + r0 * SEGMENTS, 1 + r1 * SEGMENTS
        faces.append(np.c_[a + seg, b + seg, b + nxt])
        faces.append(np.c_[a + seg, b + nxt, a + nxt])
    return np.concatenate(faces)


def _outward(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Outward winding (counter-clockwise seen from outside), like the skin."""
    tri = v[faces]
    outward = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri.mean(axis=1)) > 0
    faces[~outward] = faces[~outward][:, ::-1]
    return faces


def _colors(angle: np.ndarray) -> np.ndarray:
    """(n, 4) float32 per vertex from its angle to the gaze axis: pupil, iris, sclera, specular 0.9."""
    colors = np.empty((len(angle), 4), np.float32)
    colors[:, 3] = 0.9
    iris = (angle <= IRIS_ANGLE + 1e-9)[:, None].astype(float)
    pupil = (angle <= PUPIL_ANGLE + 1e-9)[:, None].astype(float)
    rgb = (1 - iris) * np.asarray(SCLERA) + iris * np.asarray(IRIS)
    rgb = (1 - pupil) * rgb + pupil * np.asarray(PUPIL)
    # a limbal ring: the iris darkens toward its edge, which makes the eye read as an eye
    ring = np.exp(-((angle - IRIS_ANGLE + 0.03) / 0.05) ** 2)[:, None]
    colors[:, :3] = rgb * (1 - 0.5 * ring)
    return colors
