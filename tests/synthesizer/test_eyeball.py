"""The eyeball's two caps: the light one covers what the full one covers, with a fifth of the triangles."""

import numpy as np

from synthesizer.eyeball import LIGHT_RINGS_DEG, PUPIL_ANGLE, RINGS_DEG, eyeball


def _area(v, f):
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def test_the_light_cap_spans_the_ball_with_the_same_vertices_and_colours():
    centre = np.array([1.0, 2.0, -3.0])
    v, full, light, colors, front = eyeball(centre, 1.0)
    assert np.allclose(v[front], centre + [0.0, 0.0, 1.0])  # the pupil centre looks down +z
    assert len(light) < len(full) / 4
    assert np.isin(light, np.unique(full)).all() and front in light
    # the light cap spans the sphere from the pupil to its last ring (its wider facets cut chords: a little less)
    cap = lambda deg: 1 - np.cos(np.radians(deg))  # a spherical cap's area / (2 pi r^2)
    assert 0.9 < _area(v, light).sum() / _area(v, full).sum() / (cap(LIGHT_RINGS_DEG[-1]) / cap(RINGS_DEG[-1])) < 1.0
    # every face is wound outward, as the skin is
    for f in (full, light):
        tri = v[f] - centre
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        assert (np.einsum("ij,ij->i", normal, tri.mean(axis=1)) > 0).all()
    # the light cap's pupil is as dark as the full one's: its first ring is the pupil's edge
    first_ring = light[light[:, 0] == front][:, 1:].ravel()
    assert np.allclose(colors[first_ring, :3], colors[front, :3])
    assert np.isclose(LIGHT_RINGS_DEG[0], np.degrees(PUPIL_ANGLE))
