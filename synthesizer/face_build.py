"""How the face model (`face_model`, whose docstring lists the steps 1-7) is built from the canonical face.

The build itself takes 0.05 s; the libraries it needs take 0.55 s to import (trimesh, with networkx
and scipy.spatial; matplotlib's polygon test in `mesh_ops`).  So only this module imports them, and
a process that renders a face built before reads it from the cache (`face_cache`) without them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from protocol.canonical_face import N_MESH, CanonicalFace, load_canonical_face
from protocol.feature_points import FEATURE_POINTS

from .eyeball import eyeball
from .face_model import (INNER_LIP_LOWER, INNER_LIP_UPPER, LEFT_BROW, LEFT_EYE_LOWER,
                         LEFT_EYE_UPPER, LIP_OUTLINE, OUTER_LIP_LOWER, OUTER_LIP_UPPER, RIGHT_BROW, RIGHT_EYE_LOWER,
                         RIGHT_EYE_UPPER, Eye, FaceModel, lip_line_y, measure_fapus, smoothstep)
from .mesh_ops import behind_surface, flat_grid, inside_polygon, refine_faces, remove_filling, smooth_field

COARSE_BROW = 0.75  # brow weight on the coarse level's brow outline (1 looked twice as heavy as the fine level, 0.6 washed out)
SKIN = (0.86, 0.66, 0.55)
LIP = (0.70, 0.33, 0.33)
BROW = (0.24, 0.16, 0.12)
CAVITY = (0.22, 0.06, 0.07)
SOCKET = (0.42, 0.24, 0.22)
TEETH = (0.90, 0.88, 0.82)
REFINE_RADIUS = 0.9  # cm around the lip, eye and brow contours where the mesh gets a second Loop round
OPEN_UPPER_LIDS = 380.0  # IRISD of the canonical face: how much wider the generic face's eyes are
OPEN_LOWER_LIDS = 120.0


def build_face_model(canonical: CanonicalFace | None = None, open_eyes: bool = True) -> FaceModel:
    """The face model of the module docstring, step by step (1-7)."""
    skin_v, skin_f, medium_skin_f, coarse_skin_f = _skin_mesh(canonical or load_canonical_face())
    n_skin = len(skin_v)
    parts = _MeshParts(skin_v, skin_f, _skin_colors(skin_v, skin_f))
    left, right = _add_eyes(parts, skin_v)
    cavity_back, cavity_jaw = _add_mouth_cavity(parts, skin_v)
    vertices, faces, colors = parts.arrays()
    feature_vertices = _feature_vertices(left, right)
    # Pivot of the head pose ("rotation around its center", Sec. VI): mid-height, at the back of
    # the face mask, so a nod or a turn keeps the face in the picture.
    head_centre = np.array([0.0, 0.5 * (skin_v[10][1] + skin_v[152][1]), skin_v[:, 2].min()])
    light_rest = parts.light_faces_after_skin()  # eyes with light caps, sockets, mouth
    coarse_faces = np.concatenate([coarse_skin_f, light_rest])  # the skin's faces come first
    medium_faces = np.concatenate([medium_skin_f, light_rest])
    coarse_colors = colors.copy()
    coarse_colors[:N_MESH] = _coarse_skin_colors(skin_v[:N_MESH])
    model = FaceModel(vertices, faces, colors, slice(0, n_skin), (left, right), cavity_back, cavity_jaw,
                      feature_vertices, measure_fapus(vertices, feature_vertices), head_centre,
                      coarse_faces, coarse_colors, medium_faces)
    return _with_eyes_opened(model) if open_eyes else model


def _skin_mesh(canonical: CanonicalFace) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps 1-2: the canonical mesh with its openings cut, refined; (n, 3) float64 and (m, 3) int64,
    then the first Loop round's triangles and the cut mesh's own (each over the refined mesh's first
    vertices: refinement keeps the old vertices first)."""
    base = np.array(canonical.vertices[:N_MESH])  # the mesh proper; the iris points are the analyzer's
    tri = remove_filling(canonical.triangles, [
        INNER_LIP_UPPER + INNER_LIP_LOWER, RIGHT_EYE_UPPER + RIGHT_EYE_LOWER, LEFT_EYE_UPPER + LEFT_EYE_LOWER])
    skin_v, skin_f = trimesh.remesh.subdivide_loop(base, tri, iterations=1)
    skin_v = np.asarray(skin_v, np.float64)
    skin_f = np.asarray(skin_f, np.int64)
    # A second round only where the face folds most and colours meet (lips, lids, brows): detail for the deformation
    # where it matters, half the triangles of a uniform round (triangles are llvmpipe's cost).
    points = skin_v[list(set(INNER_LIP_UPPER + INNER_LIP_LOWER + OUTER_LIP_UPPER + OUTER_LIP_LOWER
                             + RIGHT_EYE_UPPER + RIGHT_EYE_LOWER + LEFT_EYE_UPPER + LEFT_EYE_LOWER
                             + RIGHT_BROW + LEFT_BROW))]
    near = cKDTree(points).query(skin_v[skin_f].mean(axis=1))[0] < REFINE_RADIUS
    return (*refine_faces(skin_v, skin_f, near), skin_f, np.asarray(tri, np.int64))


def _skin_colors(skin_v: np.ndarray, skin_f: np.ndarray) -> np.ndarray:
    """Step 3: skin, lips (inside the outer lip contour), brows; borders softened on the mesh. (n, 4) float32."""
    n_skin = len(skin_v)
    xy = skin_v[:, :2]
    lips = inside_polygon(xy, skin_v[list(LIP_OUTLINE), :2]).astype(float)
    brows = (inside_polygon(xy, skin_v[list(RIGHT_BROW), :2]) | inside_polygon(xy, skin_v[list(LEFT_BROW), :2])).astype(float)
    return _paint(smooth_field(lips, skin_f, n_skin, 2), smooth_field(brows, skin_f, n_skin, 1))


def _paint(lips: np.ndarray, brows: np.ndarray) -> np.ndarray:
    """Per-vertex colour from how much lip and brow each vertex is (0..1): (n, 4) float32, rgb +
    specular strength (lips shine more)."""
    rgb = np.asarray(SKIN)[None] * (1 - lips[:, None]) + np.asarray(LIP)[None] * lips[:, None]
    rgb = rgb * (1 - 0.92 * brows[:, None]) + np.asarray(BROW)[None] * 0.92 * brows[:, None]
    return np.c_[rgb, 0.25 + 0.35 * lips].astype(np.float32)


def _coarse_skin_colors(base_v: np.ndarray) -> np.ndarray:
    """Step 3 for the coarse level's landmark vertices: the lip and brow outlines are landmarks, with no
    landmark inside a brow, so the outlines themselves take the colour (the triangles between them are
    then lip or brow), unsmoothed. (N_MESH, 4) float32."""
    lips = inside_polygon(base_v[:, :2], base_v[list(LIP_OUTLINE), :2]).astype(float)
    lips[list(LIP_OUTLINE + INNER_LIP_UPPER + INNER_LIP_LOWER)] = 1.0
    brows = np.zeros(len(base_v))
    brows[list(RIGHT_BROW + LEFT_BROW)] = COARSE_BROW  # its colour spreads over every triangle touching the outline
    return _paint(lips, brows)


class _MeshParts:
    """The model's parts, appended one after the other (the skin first, so vertex i < 468 is landmark i)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray):
        self._vertices, self._faces, self._colors, self._light = [], [], [], []
        self._offset = 0
        self.add(vertices, faces, colors)

    def add(self, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray, light: np.ndarray | None = None) -> slice:
        """Append a part (its faces, and ``light`` ones for small pictures if it has them, index its own
        vertices); returns its vertex range in the model."""
        part = slice(self._offset, self._offset + len(vertices))
        self._vertices.append(vertices)
        self._faces.append(faces + self._offset)
        self._light.append((faces if light is None else light) + self._offset)
        self._colors.append(colors)
        self._offset = part.stop
        return part

    def light_faces_after_skin(self) -> np.ndarray:
        """Every part's faces but the skin's, light ones where a part has them (the lighter levels' rest)."""
        return np.concatenate(self._light[1:])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vertices, faces, colors) of all parts."""
        return (np.concatenate(self._vertices), np.concatenate(self._faces),
                np.concatenate(self._colors).astype(np.float32))


def _add_eyes(parts: _MeshParts, skin_v: np.ndarray) -> tuple[Eye, Eye]:
    """Step 4: per eye, a ball centred behind its opening, wide enough to fill it corner to corner, and a
    dark socket behind the ball. Returns (left, right)."""
    eyes = []
    for side, upper, lower in (("left", LEFT_EYE_UPPER, LEFT_EYE_LOWER), ("right", RIGHT_EYE_UPPER, RIGHT_EYE_LOWER)):
        contour = skin_v[list(upper + lower)]
        width = np.ptp(contour[:, 0])
        radius = 0.56 * width
        mid_top, mid_bottom = skin_v[upper[len(upper) // 2]], skin_v[lower[len(lower) // 2]]
        centre = np.array([contour[:, 0].mean(), 0.5 * (mid_top[1] + mid_bottom[1]),
                           0.5 * (mid_top[2] + mid_bottom[2]) - 0.10 - radius])
        v, f, light, c, front = eyeball(centre, radius)
        ball = parts.add(v, f, c, light)
        eyes.append(Eye(side, centre, radius, ball.start + front, ball))
        # A dark socket behind the ball: where the lids open wider than the ball is round (the
        # corners), the opening shows flesh in shadow instead of the empty back of the mask.
        socket = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        sv = centre + [0.0, 0.0, -0.35 * radius] + 1.25 * radius * np.asarray(socket.vertices) * [1.0, 1.0, 0.8]
        parts.add(sv, np.asarray(socket.faces, np.int64), np.tile(np.array([*SOCKET, 0.0], np.float32), (len(sv), 1)))
    left, right = eyes
    return left, right


def _add_mouth_cavity(parts: _MeshParts, skin_v: np.ndarray) -> tuple[slice, slice]:
    """Step 5: the mouth cavity, following the face inside: a static back (upper teeth along the lip
    line) and in front of it the jaw plate with the lower teeth, which the jaw FAP rotates down.
    Returns their vertex ranges (back, jaw)."""
    corner_l, corner_r = skin_v[291], skin_v[61]
    half_w = 0.5 * (corner_l[0] - corner_r[0])
    y_line = lip_line_y(skin_v, np.array([0.0]))[0]
    y_top, y_chin = skin_v[2][1], skin_v[152][1]
    mouth_scale = skin_v[0][1] - skin_v[17][1]  # outer lip height

    # Wider than the mouth: a jaw dropped wide pulls the lips off the corners, and the cavity must
    # be there behind them.
    back_v, back_f = flat_grid(-1.35 * half_w, 1.35 * half_w, y_chin + 1.0, y_top - 0.3, 15, 12)
    back_v = behind_surface(back_v, skin_v, 1.7)
    teeth_up = smoothstep(y_line - 0.05, y_line + 0.05, back_v[:, 1]) * smoothstep(
        y_line + 0.25 * mouth_scale + 0.1, y_line + 0.25 * mouth_scale, back_v[:, 1])
    teeth_up *= smoothstep(0.85 * half_w, 0.6 * half_w, np.abs(back_v[:, 0]))
    throat = _throat(back_v, half_w)
    back_c = np.c_[np.asarray(CAVITY) * throat[:, None] * (1 - teeth_up[:, None]) + np.asarray(TEETH) * teeth_up[:, None],
                   0.1 + 0.5 * teeth_up].astype(np.float32)
    cavity_back = parts.add(back_v, back_f, back_c)

    jaw_v, jaw_f = flat_grid(-1.25 * half_w, 1.25 * half_w, y_chin + 1.2, y_line - 0.02, 15, 8)
    jaw_v = behind_surface(jaw_v, skin_v, 1.2)
    teeth_low = smoothstep(y_line - 0.22 * mouth_scale - 0.1, y_line - 0.22 * mouth_scale, jaw_v[:, 1])
    teeth_low *= smoothstep(0.8 * half_w, 0.55 * half_w, np.abs(jaw_v[:, 0]))
    throat = _throat(jaw_v, half_w)
    jaw_c = np.c_[np.asarray(CAVITY) * 1.2 * throat[:, None] * (1 - teeth_low[:, None])
                  + np.asarray(TEETH) * teeth_low[:, None], 0.1 + 0.5 * teeth_low].astype(np.float32)
    return cavity_back, parts.add(jaw_v, jaw_f, jaw_c)


def _throat(plate: np.ndarray, half_w: float) -> np.ndarray:
    """The cavity darkens toward its sides, so a wide-open mouth shows a throat, not a plate's edge."""
    return 1.0 - 0.75 * smoothstep(0.45 * half_w, 1.1 * half_w, np.abs(plate[:, 0]))


def _feature_vertices(left: Eye, right: Eye) -> dict[str, int]:
    """MPEG-4 feature point -> vertex: landmark i is skin vertex i, the pupils (3.5, 3.6) the eyeballs' fronts."""
    feature_vertices = {}
    for name, fp in FEATURE_POINTS.items():
        if fp.landmark < N_MESH:
            feature_vertices[name] = fp.landmark
        elif name == "3.5":
            feature_vertices[name] = left.front_vertex
        elif name == "3.6":
            feature_vertices[name] = right.front_vertex
        else:  # pragma: no cover - a new iris point in protocol would need a home here
            raise ValueError(f"feature point {name}: landmark {fp.landmark} is neither a mesh vertex nor a pupil")
    return feature_vertices


def _with_eyes_opened(model: FaceModel) -> FaceModel:
    """Step 6: the canonical mesh is a mean face with half-lidded eyes; open them a little with the
    model's own eyelid tables (FAPs 19-22 negative), then measure the FAPUs on that face."""
    from .deformation import FaceRig  # deformation builds on this module
    rig = FaceRig(model, faps=(19, 20, 21, 22))
    opened = rig.deform({19: -OPEN_UPPER_LIDS, 20: -OPEN_UPPER_LIDS, 21: -OPEN_LOWER_LIDS, 22: -OPEN_LOWER_LIDS})
    return dataclasses.replace(model, vertices=opened, fapu=measure_fapus(opened, model.feature_vertices))
