"""The generic 3D face the synthesizer animates: mesh, colours, eyes, mouth cavity, FAPUs.

Built once from the tracker's 468-vertex canonical face mesh (`protocol.canonical_face`, the same one the analyzer's pose uses), so the
MPEG-4 feature points sit on the same landmark indices the analyzer reads
(`protocol.feature_points`):

1. the triangles that fill the lip opening and the two eye openings are removed, so
   the jaw can open the mouth and the lids can close;
2. a round of Loop subdivision (trimesh), then a second round only around the
   feature points (`mesh_ops.refine_faces`, crack-free) refine it to about 4000 vertices and 7500
   triangles (the paper's model: 3000 vertices); both keep the original vertices first,
   so landmark i < 468 is still vertex i;
3. colour regions (lips, brows) are painted from the landmark contours;
4. two eyeballs (`eyeball`: caps of rings with an iris and a pupil) sit behind the eye openings,
   their fronts are feature points 3.5/3.6 (MediaPipe's iris centres 473/468), each
   with a dark socket behind it for the corners the ball does not fill;
5. a mouth cavity behind the lips: a static dark back with the upper teeth, and a
   jaw plate with the lower teeth that the jaw FAP rotates;
6. the eyes are opened a little (the canonical mean face is half-lidded) with the
   model's own eyelid tables, and the FAPUs (Table II) are measured on the result;
7. two lighter levels for smaller pictures (`FaceModel.detail_for`), both over the same vertices
   and with the eyeballs' light caps: up to 240 rows the first Loop round's own triangles (the
   second round's cover under a pixel there), colours as painted; up to 160 rows the cut
   canonical mesh's own triangles, its lip and brow outlines painted, so a gallery thumbnail
   costs a third of the fine level's rasterizer work.

The head pose pivots about `FaceModel.head_centre`; everything (eyes, cavity) turns with it.

Axes are the face frame of `protocol.vocabulary` (x the face's left, y up, z forward);
the canonical mesh already uses them (checked: landmark 263, the face's left outer eye
corner, has x > 0).  Units are the canonical mesh's centimetres.

Everything is plain arrays (trimesh style): ``vertices`` (n, 3) float64, ``faces``
(m, 3) int64, ``colors`` (n, 4) float32 (rgb + specular strength).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from protocol.canonical_face import N_MESH, CanonicalFace, load_canonical_face
from protocol.feature_points import FEATURE_POINTS
from protocol.vocabulary import FAPU_POINTS, fapus_from_points

from .eyeball import eyeball
from .mesh_ops import behind_surface, flat_grid, inside_polygon, refine_faces, remove_filling, smooth_field

# Landmark contours of the canonical mesh (MediaPipe's FACEMESH_* connection sets), ordered
# from the face's right to its left.  Inner lips: upper and lower share the two corners.
INNER_LIP_UPPER = (78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308)
INNER_LIP_LOWER = (78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308)
OUTER_LIP_UPPER = (61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291)
OUTER_LIP_LOWER = (61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291)
# Eyes, outer corner first for the face's right eye (33), inner corner first for the left (362).
RIGHT_EYE_UPPER = (33, 246, 161, 160, 159, 158, 157, 173, 133)
RIGHT_EYE_LOWER = (33, 7, 163, 144, 145, 153, 154, 155, 133)
LEFT_EYE_UPPER = (362, 398, 384, 385, 386, 387, 388, 466, 263)
LEFT_EYE_LOWER = (362, 382, 381, 380, 374, 373, 390, 249, 263)
LIP_OUTLINE = OUTER_LIP_UPPER + OUTER_LIP_LOWER[::-1][1:-1]  # the outer lip contour as one closed polygon
RIGHT_BROW = (70, 63, 105, 66, 107, 55, 65, 52, 53, 46)  # upper edge out->in, lower edge in->out
LEFT_BROW = (300, 293, 334, 296, 336, 285, 295, 282, 283, 276)

COARSE_MAX_HEIGHT = 160  # px: pictures this tall or smaller are drawn with the coarse level (FaceModel.detail_for)
# px: up to this tall, the medium level (no second Loop round, light eyeballs): at 320x240 it draws within 0.3 of 255
# of the fine level, per pixel on average, with under half the triangles
MEDIUM_MAX_HEIGHT = 240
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


@dataclass(frozen=True)
class Eye:
    side: str  # "left" / "right", the face's own
    centre: np.ndarray  # (3,) eyeball centre
    radius: float
    front_vertex: int  # vertex index of the pupil centre (feature point 3.5 / 3.6)
    vertices: slice  # this eyeball's vertex range in the model


@dataclass(frozen=True)
class FaceModel:
    vertices: np.ndarray  # (n, 3) float64, neutral positions
    faces: np.ndarray  # (m, 3) int64, counter-clockwise seen from outside
    colors: np.ndarray  # (n, 4) float32: rgb in [0, 1], specular strength
    face_vertices: slice  # the skin surface (vertex i < 468 is landmark i)
    eyes: tuple[Eye, Eye]  # (left, right)
    cavity_back: slice  # static mouth back with the upper teeth
    cavity_jaw: slice  # jaw plate with the lower teeth (moves with FAP 3)
    feature_vertices: dict[str, int]  # MPEG-4 feature point "2.1" -> vertex index
    fapu: dict[str, float] = field(default_factory=dict)  # FAPU name -> centimetres per unit
    head_centre: np.ndarray = field(default_factory=lambda: np.zeros(3))  # pose rotation pivot
    # The lighter levels for smaller pictures (`detail_for`), over the same vertices (so every
    # deformation is the fine level's): the first Loop round's skin triangles (the fine colours serve),
    # and the canonical mesh's own with colours painted for them.
    coarse_faces: np.ndarray | None = None
    coarse_colors: np.ndarray | None = None
    medium_faces: np.ndarray | None = None

    def detail_for(self, height: int) -> tuple[np.ndarray, np.ndarray]:
        """(faces, colors) to draw a picture ``height`` pixels tall.  In small pictures llvmpipe's work
        per triangle, not per pixel, is most of a frame: the second Loop round's skin triangles cover
        under a pixel at `MEDIUM_MAX_HEIGHT` rows (median 0.7 px), the first round's about two at
        `COARSE_MAX_HEIGHT`, so each level leaves out triangles the picture cannot show."""
        if height <= COARSE_MAX_HEIGHT and self.coarse_faces is not None:
            return self.coarse_faces, self.coarse_colors
        if height <= MEDIUM_MAX_HEIGHT and self.medium_faces is not None:
            return self.medium_faces, self.colors
        return self.faces, self.colors

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    def point(self, name: str) -> np.ndarray:
        """Neutral position of an MPEG-4 feature point."""
        return self.vertices[self.feature_vertices[name]]


# --- helpers on arrays -------------------------------------------------------------------

def contour_y(vertices: np.ndarray, contour: tuple[int, ...], x: np.ndarray) -> np.ndarray:
    """y of a left-to-right landmark polyline at abscissae x (held flat beyond its ends)."""
    p = vertices[list(contour)]
    order = np.argsort(p[:, 0])
    return np.interp(x, p[order, 0], p[order, 1])


def lip_line_y(vertices: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The line between the lips: midway between the inner upper and lower lip contours."""
    return 0.5 * (contour_y(vertices, INNER_LIP_UPPER, x) + contour_y(vertices, INNER_LIP_LOWER, x))


def smoothstep(edge0: float | np.ndarray, edge1: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


# --- building ----------------------------------------------------------------------------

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


def measure_fapus(vertices: np.ndarray, feature_vertices: dict[str, int]) -> dict[str, float]:
    """Table II (`protocol.vocabulary.fapus_from_points`) on the model's neutral face: centimetres per FAPU."""
    return fapus_from_points({name: vertices[feature_vertices[name]] for name in FAPU_POINTS})


@functools.lru_cache(maxsize=1)
def default_face_model() -> FaceModel:
    """The face model, built once per process (about 0.2 s)."""
    return build_face_model()
