"""Posing only what a level of detail draws (`FaceModel.detail_for`), as a mesh of its own.

A lighter level's triangles use part of the mesh: at 120 rows the coarse level draws 1,290 of the
5,665 vertices.  Their normals are still the fine surface's (a level's own normals light the face
differently: README, "Performance (synthesizer)"), so a drawn vertex needs its fine neighbours too:
4,932 of the 10,890 fine faces touch a drawn vertex, and they use 3,985 vertices.  `LevelPoser`
deforms and turns those alone (`FaceAnimator.turn`, as the whole mesh is turned), makes the normals from those fine faces, and hands the renderer
the drawn vertices only, with the level's triangles numbered over them (`faces`, `drawn`).  The
picture is bit for bit the one drawn from the whole posed mesh (tested): each deformed vertex is
the same rows of the same sparse map, each normal the same sum over the same fine faces in the
same order, and the triangles are the same, in the same order.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .renderer import NormalEstimator


class LevelPoser:
    """``poser(fap_values, yaw, pitch, roll) -> (vertices, normals)``, each (len(drawn), 3) float32,
    for a level drawn with ``faces`` (indices into the whole mesh).

    drawn: the mesh's vertices the level's triangles use, in mesh order; faces: those triangles
    numbered over ``drawn``; where the level uses the whole mesh, `FaceAnimator.pose` as it is."""

    def __init__(self, animator, faces: np.ndarray):
        self.animator = animator
        mesh = animator.face
        faces = np.asarray(faces, dtype=np.int64)
        self.drawn = np.unique(faces)
        self.whole = len(self.drawn) == mesh.n_vertices
        if self.whole:
            self.faces = faces
            return
        fine = np.asarray(mesh.faces, dtype=np.int64)
        touching = fine[np.isin(fine, self.drawn).any(axis=1)]  # the fine faces, in their order
        needed = np.unique(touching)  # the drawn vertices and their fine neighbours
        local = np.full(mesh.n_vertices, -1, dtype=np.int64)
        local[needed] = np.arange(len(needed))
        self._deform = animator.rig.deformer_for(needed)
        self._normals = NormalEstimator(local[touching], len(needed))
        self._drawn_rows = local[self.drawn]
        numbered = np.full(mesh.n_vertices, -1, dtype=np.int64)
        numbered[self.drawn] = np.arange(len(self.drawn))
        self.faces = numbered[faces]

    def __call__(self, fap_values: Mapping[int, float], yaw: float, pitch: float,
                 roll: float) -> tuple[np.ndarray, np.ndarray]:
        if self.whole:
            return self.animator.pose(fap_values, yaw, pitch, roll)
        posed = self.animator.turn(self._deform(self.animator.interpret(fap_values)), yaw, pitch, roll)
        normals = self._normals(posed)
        return np.take(posed, self._drawn_rows, axis=0), np.take(normals, self._drawn_rows, axis=0)
