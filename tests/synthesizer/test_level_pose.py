"""synthesizer.level_pose: a lighter level posed and drawn as a mesh of its own gives the very picture
the whole posed mesh gives."""

import numpy as np
import pytest

from synthesizer.face_model import COARSE_MAX_HEIGHT, MEDIUM_MAX_HEIGHT
from synthesizer.level_pose import LevelPoser
from synthesizer.pipeline import FaceAnimator, FrameRenderer
from synthesizer.renderer import Renderer

POSES = [({3: 400.0, 59: 200.0, 60: 200.0}, 10.0, 5.0, 0.0),  # jaw open, a smile, turned
         ({31: 120.0, 32: 80.0, 19: 300.0, 23: 40.0}, -25.0, -8.0, 6.0)]  # brows up, a lid down, gaze


@pytest.fixture(scope="module")
def animator():
    return FaceAnimator()


@pytest.mark.parametrize("height", [COARSE_MAX_HEIGHT, MEDIUM_MAX_HEIGHT])
def test_the_drawn_vertices_and_their_normals_are_the_whole_meshs(animator, height):
    poser = LevelPoser(animator, animator.face.detail_for(height)[0])
    assert not poser.whole and len(poser.drawn) < animator.face.n_vertices
    for faps, *angles in POSES:
        vertices, normals = poser(faps, *angles)
        whole_vertices, whole_normals = animator.pose(faps, *angles)
        assert np.array_equal(vertices, whole_vertices[poser.drawn])
        assert np.array_equal(normals, whole_normals[poser.drawn])


@pytest.mark.parametrize("height", [COARSE_MAX_HEIGHT, MEDIUM_MAX_HEIGHT])
def test_a_level_draws_bit_for_bit_the_picture_of_the_whole_posed_mesh(animator, height):
    width = height * 4 // 3
    faces, colors = animator.face.detail_for(height)
    level = FrameRenderer(width, height, animator=animator)
    whole = Renderer(faces, colors, animator.face.n_vertices, width, height)
    try:
        for faps, *angles in POSES:
            assert np.array_equal(level.render_faps(faps, *angles), whole.render(*animator.pose(faps, *angles)))
    finally:
        level.close()
        whole.release()


def test_the_fine_level_is_the_whole_mesh_as_it_is(animator):
    poser = LevelPoser(animator, animator.face.faces)
    assert poser.whole and poser.faces is not None and len(poser.drawn) == animator.face.n_vertices
    faps, *angles = POSES[0]
    assert all(np.array_equal(a, b) for a, b in zip(poser(faps, *angles), animator.pose(faps, *angles)))
