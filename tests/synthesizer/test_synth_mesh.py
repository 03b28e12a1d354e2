"""The canonical mesh reader and the face model built from it."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.feature_points import FEATURE_POINTS
from protocol.canonical_face import MeshFormatError, load_canonical_face, parse_geometry_metadata
from synthesizer.face_model import (INNER_LIP_LOWER, INNER_LIP_UPPER, LEFT_EYE_LOWER, LEFT_EYE_UPPER,
                                    default_face_model)


def test_canonical_mesh_has_the_trackers_468_vertices_and_face_frame_axes():
    mesh = load_canonical_face()
    assert mesh.vertices.shape == (478, 3) and mesh.uvs.shape == (468, 2)  # 468 mesh vertices + 10 iris points
    assert mesh.triangles.shape[1] == 3 and mesh.triangles.max() < 468
    assert np.count_nonzero(mesh.procrustes_weights) > 10
    v = mesh.vertices
    assert v[263, 0] > v[33, 0]  # the face's left outer eye corner is on +x
    assert v[10, 1] > v[152, 1]  # forehead above chin: y up
    assert v[1, 2] > v[234, 2]  # nose tip in front of the cheek edge: z forward


@pytest.mark.parametrize("data", [b"\x0a\xff\xff\xff\x0f", b"\x0a\x05abc", b"\x0f", b""])
def test_malformed_metadata_is_a_clear_error(data):
    with pytest.raises(MeshFormatError):
        parse_geometry_metadata(data)


def test_face_model_size_and_feature_points():
    face = default_face_model()
    skin = face.face_vertices
    assert skin.stop - skin.start >= 3000
    assert face.n_vertices == len(face.colors) and face.faces.max() < face.n_vertices
    assert set(face.feature_vertices) == set(FEATURE_POINTS)
    # Landmarks below 468 keep their index; the pupils are the eyeballs' front vertices.
    canonical = load_canonical_face().vertices
    for name, fp in FEATURE_POINTS.items():
        if fp.landmark < 468:
            assert face.feature_vertices[name] == fp.landmark
            assert np.linalg.norm(face.vertices[fp.landmark] - canonical[fp.landmark]) < 0.6
    left, right = face.eyes
    assert face.point("3.5")[0] > 0 > face.point("3.6")[0]
    assert face.feature_vertices["3.5"] in range(left.vertices.start, left.vertices.stop)
    for fapu, value in face.fapu.items():
        assert value > 0, fapu


def _shares_triangle(faces, a, b):
    return bool(((faces == a).any(axis=1) & (faces == b).any(axis=1)).any())


def test_lip_and_eye_openings_are_open():
    faces = default_face_model().faces
    # No triangle joins the upper and lower inner lip (away from the corners), nor the two lids.
    for up, low in zip(INNER_LIP_UPPER[2:-2], INNER_LIP_LOWER[2:-2]):
        assert not _shares_triangle(faces, up, low)
    for up, low in zip(LEFT_EYE_UPPER[2:-2], LEFT_EYE_LOWER[2:-2]):
        assert not _shares_triangle(faces, up, low)


def test_eyeballs_sit_behind_the_eye_openings_and_lips_are_coloured():
    face = default_face_model()
    for eye, top, bottom in ((face.eyes[0], "3.1", "3.3"), (face.eyes[1], "3.2", "3.4")):
        front = face.vertices[eye.front_vertex]
        assert face.point(bottom)[1] < front[1] < face.point(top)[1]
        assert front[2] < min(face.point(top)[2], face.point(bottom)[2])  # behind the lids
        iris = face.colors[eye.front_vertex, :3]
        assert iris.mean() < 0.2  # the pupil is dark, the sclera light
        assert face.colors[eye.vertices, :3].max() > 0.85
    lip, cheek = face.colors[14, :3], face.colors[205, :3]
    assert lip[0] - lip[1] > cheek[0] - cheek[1]  # lips are redder than skin


def test_skin_is_one_crack_free_surface_with_four_openings():
    import trimesh

    face = default_face_model()
    n = face.face_vertices.stop
    skin = face.faces[(face.faces < n).all(axis=1)]
    mesh = trimesh.Trimesh(face.vertices[:n], skin, process=False)
    counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)[1]
    assert counts.max() == 2  # manifold: no edge in three triangles
    # Border edges form closed loops: the outline, the mouth and the two eyes, and nothing else
    # (a T-junction left by the partial refinement would show up as an extra border).
    border = mesh.edges_sorted[trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)]
    graph = trimesh.graph.nx.Graph()
    graph.add_edges_from(map(tuple, border))
    assert trimesh.graph.nx.number_connected_components(graph) == 4
    assert all(d == 2 for _, d in graph.degree())
    assert len(trimesh.graph.connected_components(mesh.face_adjacency)) == 1


def test_partial_refinement_splits_only_what_it_must():
    from synthesizer.mesh_ops import refine_faces

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    f = np.array([[0, 1, 2], [1, 3, 2]])
    v2, f2 = refine_faces(v, f, np.array([True, False]))
    assert len(f2) == 4 + 2  # the selected face in four, its neighbour halved toward the shared edge
    assert np.allclose(v2[:4], v)  # old vertices keep place and index
    area = lambda vv, ff: 0.5 * np.abs(np.cross(vv[ff[:, 1]] - vv[ff[:, 0]], vv[ff[:, 2]] - vv[ff[:, 0]])[:, 2]).sum()
    assert area(v2, f2) == pytest.approx(area(v, f))  # flat: the new points stay in the plane


def test_small_pictures_draw_the_coarse_level_over_the_same_vertices():
    from protocol.canonical_face import N_MESH
    from synthesizer.face_model import COARSE_MAX_HEIGHT, LEFT_BROW, RIGHT_BROW, MEDIUM_MAX_HEIGHT

    face = default_face_model()
    assert face.detail_for(MEDIUM_MAX_HEIGHT + 1) == (face.faces, face.colors)
    faces, colors = face.detail_for(COARSE_MAX_HEIGHT)
    assert len(faces) < len(face.faces) / 2
    n_skin = face.face_vertices.stop
    skin = (faces < n_skin).all(axis=1)
    assert faces[skin].max() < N_MESH  # the coarse skin is the canonical mesh's own triangles
    _assert_light_eyes_and_the_rest_as_fine(face, faces[~skin])
    # the brows are outlines of landmarks with none inside: the coarse level paints the outlines
    brow = list(RIGHT_BROW + LEFT_BROW)
    assert colors[brow, :3].sum(axis=1).max() < colors[10, :3].sum() - 0.5  # darker than the forehead (landmark 10)
    assert face.colors[brow, :3].sum(axis=1).mean() > colors[brow, :3].sum(axis=1).mean()


def skin_of(face, faces):
    return (faces < face.face_vertices.stop).all(axis=1)


def _assert_light_eyes_and_the_rest_as_fine(face, rest):
    """A lighter level's faces beyond the skin: each eyeball a light cap over its own vertices, the
    sockets and the mouth as the fine level has them."""
    fine_rest = face.faces[~skin_of(face, face.faces)]
    in_ball = lambda f, eye: ((f >= eye.vertices.start) & (f < eye.vertices.stop)).all(axis=1)
    for eye in face.eyes:
        light, full = rest[in_ball(rest, eye)], fine_rest[in_ball(fine_rest, eye)]
        assert 0 < len(light) < len(full) / 3
        assert eye.front_vertex in light  # the pupil's centre is drawn
        assert np.isin(light, full).all()  # the same vertices, fewer of them
    balls = lambda f: in_ball(f, face.eyes[0]) | in_ball(f, face.eyes[1])
    np.testing.assert_array_equal(rest[~balls(rest)], fine_rest[~balls(fine_rest)])


def test_mid_size_pictures_draw_the_first_loop_round_over_the_same_vertices():
    from synthesizer.face_model import COARSE_MAX_HEIGHT, MEDIUM_MAX_HEIGHT

    face = default_face_model()
    faces, colors = face.detail_for(MEDIUM_MAX_HEIGHT)
    assert face.detail_for(COARSE_MAX_HEIGHT + 1)[0] is faces
    assert colors is face.colors  # the fine level's painting serves its vertices
    n_skin = face.face_vertices.stop
    skin = (faces < n_skin).all(axis=1)
    fine_skin = (face.faces < n_skin).all(axis=1)
    assert len(face.coarse_faces) < len(faces) < 0.7 * len(face.faces)
    assert skin.sum() > 3 * (face.coarse_faces < n_skin).all(axis=1).sum()  # one Loop round: four to one
    assert faces[skin].max() < face.faces[fine_skin].max()  # over the first vertices only: refinement adds the rest
    _assert_light_eyes_and_the_rest_as_fine(face, faces[~skin])
    # the same surface: every skin vertex it uses is a vertex of the fine level's skin triangles
    assert np.isin(np.unique(faces[skin]), np.unique(face.faces[fine_skin])).all()


def test_the_coarse_level_draws_nearly_the_fine_picture():
    from synthesizer.pipeline import FaceAnimator
    from synthesizer.renderer import Renderer

    animator = FaceAnimator()
    face = animator.face
    vertices, normals = animator.pose({3: 400.0, 59: 200.0, 60: 200.0}, 10.0, 5.0, 0.0)  # jaw open, a smile, turned

    def draw(faces, colors):
        r = Renderer(faces, colors, face.n_vertices, 160, 120)
        try:
            return r.render(vertices, normals).astype(float)
        finally:
            r.release()

    fine, coarse = draw(face.faces, face.colors), draw(*face.detail_for(120))
    assert np.abs(coarse - fine).mean() < 4.0  # of 255: the same face, eyes and open mouth in place
    assert np.abs(coarse - fine).mean() > 0.0  # and it is another mesh


def test_the_medium_level_draws_the_fine_picture_at_its_size():
    from synthesizer.face_model import MEDIUM_MAX_HEIGHT
    from synthesizer.pipeline import FaceAnimator
    from synthesizer.renderer import Renderer

    animator = FaceAnimator()
    face = animator.face
    vertices, normals = animator.pose({3: 400.0, 59: 200.0, 60: 200.0, 31: 100.0}, -15.0, 5.0, 3.0)
    width = MEDIUM_MAX_HEIGHT * 4 // 3

    def draw(faces, colors):
        r = Renderer(faces, colors, face.n_vertices, width, MEDIUM_MAX_HEIGHT)
        try:
            return r.render(vertices, normals).astype(float)
        finally:
            r.release()

    fine, medium, coarse = (draw(face.faces, face.colors), draw(*face.detail_for(MEDIUM_MAX_HEIGHT)),
                            draw(face.coarse_faces, face.coarse_colors))
    assert 0.0 < np.abs(medium - fine).mean() < 1.0  # another mesh, the same picture to within a level of 255
    assert np.abs(medium - fine).mean() < 0.25 * np.abs(coarse - fine).mean()  # the coarse level would show
