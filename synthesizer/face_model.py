"""The generic 3D face the synthesizer animates: mesh, colours, eyes, mouth cavity, FAPUs.

Built once from the tracker's 468-vertex canonical face mesh (`protocol.canonical_face`, the same one the analyzer's pose uses), so the
MPEG-4 feature points sit on the same landmark indices the analyzer reads
(`protocol.feature_points`):

1. the triangles that fill the lip opening and the two eye openings are removed, so
   the jaw can open the mouth and the lids can close;
2. a round of Loop subdivision (trimesh), then a second round only around the
   feature points (`refine_faces`, crack-free) refine it to about 4000 vertices and 7500
   triangles (the paper's model: 3000 vertices); both keep the original vertices first,
   so landmark i < 468 is still vertex i;
3. colour regions (lips, brows) are painted from the landmark contours;
4. two eyeballs (icospheres with an iris and a pupil) sit behind the eye openings,
   their fronts are feature points 3.5/3.6 (MediaPipe's iris centres 473/468), each
   with a dark socket behind it for the corners the ball does not fill;
5. a mouth cavity behind the lips: a static dark back with the upper teeth, and a
   jaw plate with the lower teeth that the jaw FAP rotates;
6. the eyes are opened a little (the canonical mean face is half-lidded) with the
   model's own eyelid tables, and the FAPUs (Table II) are measured on the result.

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
from matplotlib.path import Path as PolygonPath
from scipy.spatial import cKDTree

from protocol.feature_points import FEATURE_POINTS
from protocol.vocabulary import FAPU_POINTS, fapus_from_points

from protocol.canonical_face import N_MESH, CanonicalFace, load_canonical_face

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
RIGHT_BROW = (70, 63, 105, 66, 107, 55, 65, 52, 53, 46)  # upper edge out->in, lower edge in->out
LEFT_BROW = (300, 293, 334, 296, 336, 285, 295, 282, 283, 276)

SKIN = (0.86, 0.66, 0.55)
LIP = (0.70, 0.33, 0.33)
BROW = (0.24, 0.16, 0.12)
SCLERA = (0.93, 0.92, 0.89)
IRIS = (0.40, 0.28, 0.16)
PUPIL = (0.03, 0.03, 0.03)
CAVITY = (0.22, 0.06, 0.07)
SOCKET = (0.42, 0.24, 0.22)
TEETH = (0.90, 0.88, 0.82)

IRIS_ANGLE = np.radians(34.0)  # iris radius as seen from the eyeball centre
PUPIL_ANGLE = np.radians(14.0)
# Rings of the eyeball cap, degrees from the gaze axis: on the pupil (14) and iris (34) edges,
# a pair either side of each edge to keep the colour step sharp, sparse past the iris.
EYE_RINGS_DEG = (5.0, 10.0, 13.0, 14.0, 15.5, 21.0, 27.0, 32.0, 34.0, 36.0, 42.0, 55.0, 72.0, 90.0, 112.0,
                 137.0, 162.0)
EYE_SEGMENTS = 28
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

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    def point(self, name: str) -> np.ndarray:
        """Neutral position of an MPEG-4 feature point."""
        return self.vertices[self.feature_vertices[name]]


# --- helpers on arrays -------------------------------------------------------------------

def _remove_filling(triangles: np.ndarray, loops: list[tuple[int, ...]]) -> np.ndarray:
    """Drop triangles whose three corners all lie on one opening's contour (they fill the hole)."""
    keep = np.ones(len(triangles), bool)
    for loop in loops:
        on = np.isin(triangles, np.asarray(loop)).all(axis=1)
        keep &= ~on
    return triangles[keep]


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


def _inside(points_xy: np.ndarray, polygon_xy: np.ndarray) -> np.ndarray:
    return PolygonPath(polygon_xy).contains_points(points_xy)


def _smooth_field(values: np.ndarray, faces: np.ndarray, n: int, rounds: int) -> np.ndarray:
    """Average a per-vertex field with its neighbours a few times (soft region borders)."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    import scipy.sparse as sp
    adj = sp.coo_matrix((np.ones(len(edges) * 2), (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                        shape=(n, n)).tocsr()
    adj.data[:] = 1.0
    adj = adj + sp.identity(n, format="csr")
    deg = np.asarray(adj.sum(axis=1)).ravel()
    for _ in range(rounds):
        values = adj @ values / deg[:, None] if values.ndim == 2 else adj @ values / deg
    return values


def refine_faces(vertices: np.ndarray, faces: np.ndarray, selected: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split the selected triangles 1:4 with Loop's edge rule, crack-free (red-green refinement).

    A face with two or three split edges is split 1:4 too (repeated until stable); a face with
    one split edge is halved toward it, so no T-junction is left.  New edge points follow Loop
    (3/8 of the edge's ends + 1/8 of the opposite corners; midpoints on the border); the old
    vertices keep their place and their index.  Returns (vertices, faces).
    """
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    edges = mesh.edges_unique
    face_edges = mesh.faces_unique_edges  # (m, 3): edges (0,1), (1,2), (2,0) of each face
    red = np.asarray(selected, bool).copy()
    while True:
        split = np.zeros(len(edges), bool)
        split[face_edges[red].ravel()] = True
        count = split[face_edges].sum(axis=1)
        grown = red | (count >= 2)
        if np.array_equal(grown, red):
            break
        red = grown
    # Loop's odd rule needs the corners opposite each edge (one on the border, two inside).
    opposite = faces[:, [2, 0, 1]]
    opp_sum = np.zeros((len(edges), 3))
    opp_n = np.zeros(len(edges))
    np.add.at(opp_sum, face_edges.ravel(), vertices[opposite.ravel()])
    np.add.at(opp_n, face_edges.ravel(), 1)
    ends = vertices[edges[split]].sum(axis=1)
    inner = opp_n[split] == 2
    new = np.where(inner[:, None], 0.375 * ends + 0.125 * opp_sum[split], 0.5 * ends)
    mid = np.full(len(edges), -1)
    mid[split] = len(vertices) + np.arange(split.sum())
    m = mid[face_edges]  # (m, 3): midpoint of edge (0,1), (1,2), (2,0) or -1
    a, b, c = faces.T
    out = [faces[~red & (count == 0)]]
    r = red
    out += [np.c_[a[r], m[r, 0], m[r, 2]], np.c_[m[r, 0], b[r], m[r, 1]], np.c_[m[r, 2], m[r, 1], c[r]],
            np.c_[m[r, 0], m[r, 1], m[r, 2]]]
    green = ~red & (count == 1)
    for k, (p, q, o) in enumerate(((a, b, c), (b, c, a), (c, a, b))):  # the split edge is (p, q)
        g = green & (m[:, k] >= 0)
        out += [np.c_[p[g], m[g, k], o[g]], np.c_[m[g, k], q[g], o[g]]]
    return np.vstack([vertices, new]), np.concatenate(out)


def _eyeball(centre: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """An eyeball of rings about the gaze axis (+z); vertex 0 is the pupil centre.

    Rings sit exactly on the pupil and iris edges (round, crisp borders from vertex colours)
    and are dense only where the iris is, sparse toward the back (seen only through the lid
    corners of a turned head; a small hole at the back pole is never seen).  About 900
    triangles a ball instead of a comparable icosphere's 1280.
    """
    angles = np.radians(EYE_RINGS_DEG)
    around = np.linspace(0, 2 * np.pi, EYE_SEGMENTS, endpoint=False)
    ring_v = np.stack([np.sin(angles)[:, None] * np.cos(around)[None], np.sin(angles)[:, None] * np.sin(around)[None],
                       np.repeat(np.cos(angles)[:, None], EYE_SEGMENTS, axis=1)], axis=-1).reshape(-1, 3)
    v = np.vstack([[0.0, 0.0, 1.0], ring_v])
    angle = np.r_[0.0, np.repeat(angles, EYE_SEGMENTS)]
    seg = np.arange(EYE_SEGMENTS)
    nxt = (seg + 1) % EYE_SEGMENTS
    faces = [np.c_[np.zeros(EYE_SEGMENTS, np.int64), 1 + seg, 1 + nxt]]  # the fan around the pupil centre
    for r in range(len(angles) - 1):
        a, b = 1 + r * EYE_SEGMENTS, 1 + (r + 1) * EYE_SEGMENTS
        faces.append(np.c_[a + seg, b + seg, b + nxt])
        faces.append(np.c_[a + seg, b + nxt, a + nxt])
    faces = np.concatenate(faces)
    colors = np.empty((len(v), 4), np.float32)
    colors[:, 3] = 0.9
    iris = (angle <= IRIS_ANGLE + 1e-9)[:, None].astype(float)
    pupil = (angle <= PUPIL_ANGLE + 1e-9)[:, None].astype(float)
    rgb = (1 - iris) * np.asarray(SCLERA) + iris * np.asarray(IRIS)
    rgb = (1 - pupil) * rgb + pupil * np.asarray(PUPIL)
    # a limbal ring: the iris darkens toward its edge, which makes the eye read as an eye
    ring = np.exp(-((angle - IRIS_ANGLE + 0.03) / 0.05) ** 2)[:, None]
    colors[:, :3] = rgb * (1 - 0.5 * ring)
    # Outward winding (counter-clockwise seen from outside), like the skin.
    tri = v[faces]
    outward = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri.mean(axis=1)) > 0
    faces[~outward] = faces[~outward][:, ::-1]
    return centre + radius * v, faces, colors, 0


def _grid(x0: float, x1: float, y0: float, y1: float, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat (nx x ny) vertex grid in xy, triangles facing +z."""
    xs, ys = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny))
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)]
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    return v, faces


def _behind_surface(plate: np.ndarray, skin: np.ndarray, depth: float) -> np.ndarray:
    """Give each plate vertex the z of the nearest skin vertex (in xy) minus depth: it follows the face inside."""
    tree = cKDTree(skin[:, :2])
    _, nearest = tree.query(plate[:, :2], k=6)
    out = plate.copy()
    out[:, 2] = skin[nearest, 2].mean(axis=1) - depth
    return out


# --- building ----------------------------------------------------------------------------

def build_face_model(canonical: CanonicalFace | None = None, open_eyes: bool = True) -> FaceModel:
    canonical = canonical or load_canonical_face()
    base = np.array(canonical.vertices[:N_MESH])  # the mesh proper; the iris points are the analyzer's
    tri = _remove_filling(canonical.triangles, [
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
    skin_v, skin_f = refine_faces(skin_v, skin_f, near)
    n_skin = len(skin_v)

    # Colours: skin, lips (inside the outer lip contour), brows; borders softened on the mesh.
    xy = skin_v[:, :2]
    lips = _inside(xy, skin_v[list(OUTER_LIP_UPPER + OUTER_LIP_LOWER[::-1][1:-1]), :2]).astype(float)
    brows = (_inside(xy, skin_v[list(RIGHT_BROW), :2]) | _inside(xy, skin_v[list(LEFT_BROW), :2])).astype(float)
    lips = _smooth_field(lips, skin_f, n_skin, 2)
    brows = _smooth_field(brows, skin_f, n_skin, 1)
    rgb = np.asarray(SKIN)[None] * (1 - lips[:, None]) + np.asarray(LIP)[None] * lips[:, None]
    rgb = rgb * (1 - 0.92 * brows[:, None]) + np.asarray(BROW)[None] * 0.92 * brows[:, None]
    skin_c = np.c_[rgb, 0.25 + 0.35 * lips].astype(np.float32)

    parts_v, parts_f, parts_c = [skin_v], [skin_f], [skin_c]
    offset = n_skin

    def add(v: np.ndarray, f: np.ndarray, c: np.ndarray) -> slice:
        nonlocal offset
        parts_v.append(v)
        parts_f.append(f + offset)
        parts_c.append(c)
        s = slice(offset, offset + len(v))
        offset += len(v)
        return s

    # Eyes: centred behind each opening, the ball wide enough to fill it corner to corner.
    eyes = []
    for side, upper, lower in (("left", LEFT_EYE_UPPER, LEFT_EYE_LOWER), ("right", RIGHT_EYE_UPPER, RIGHT_EYE_LOWER)):
        contour = skin_v[list(upper + lower)]
        width = np.ptp(contour[:, 0])
        radius = 0.56 * width
        mid_top, mid_bottom = skin_v[upper[len(upper) // 2]], skin_v[lower[len(lower) // 2]]
        centre = np.array([contour[:, 0].mean(), 0.5 * (mid_top[1] + mid_bottom[1]),
                           0.5 * (mid_top[2] + mid_bottom[2]) - 0.10 - radius])
        v, f, c, front = _eyeball(centre, radius)
        s = add(v, f, c)
        eyes.append(Eye(side, centre, radius, s.start + front, s))
        # A dark socket behind the ball: where the lids open wider than the ball is round (the
        # corners), the opening shows flesh in shadow instead of the empty back of the mask.
        socket = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        sv = centre + [0.0, 0.0, -0.35 * radius] + 1.25 * radius * np.asarray(socket.vertices) * [1.0, 1.0, 0.8]
        add(sv, np.asarray(socket.faces, np.int64), np.tile(np.array([*SOCKET, 0.0], np.float32), (len(sv), 1)))

    # Mouth cavity, following the face inside: a static back (upper teeth along the lip line)
    # and in front of it the jaw plate with the lower teeth, which the jaw FAP rotates down.
    corner_l, corner_r = skin_v[291], skin_v[61]
    half_w = 0.5 * (corner_l[0] - corner_r[0])
    y_line = lip_line_y(skin_v, np.array([0.0]))[0]
    y_top, y_chin = skin_v[2][1], skin_v[152][1]
    mouth_scale = skin_v[0][1] - skin_v[17][1]  # outer lip height

    # Wider than the mouth: a jaw dropped wide pulls the lips off the corners, and the cavity must
    # be there behind them.
    back_v, back_f = _grid(-1.35 * half_w, 1.35 * half_w, y_chin + 1.0, y_top - 0.3, 15, 12)
    back_v = _behind_surface(back_v, skin_v, 1.7)
    teeth_up = smoothstep(y_line - 0.05, y_line + 0.05, back_v[:, 1]) * smoothstep(
        y_line + 0.25 * mouth_scale + 0.1, y_line + 0.25 * mouth_scale, back_v[:, 1])
    teeth_up *= smoothstep(0.85 * half_w, 0.6 * half_w, np.abs(back_v[:, 0]))
    # The cavity darkens toward its sides, so a wide-open mouth shows a throat, not a plate's edge.
    throat = 1.0 - 0.75 * smoothstep(0.45 * half_w, 1.1 * half_w, np.abs(back_v[:, 0]))
    back_c = np.c_[np.asarray(CAVITY) * throat[:, None] * (1 - teeth_up[:, None]) + np.asarray(TEETH) * teeth_up[:, None],
                   0.1 + 0.5 * teeth_up].astype(np.float32)
    cavity_back = add(back_v, back_f, back_c)

    jaw_v, jaw_f = _grid(-1.25 * half_w, 1.25 * half_w, y_chin + 1.2, y_line - 0.02, 15, 8)
    jaw_v = _behind_surface(jaw_v, skin_v, 1.2)
    teeth_low = smoothstep(y_line - 0.22 * mouth_scale - 0.1, y_line - 0.22 * mouth_scale, jaw_v[:, 1])
    teeth_low *= smoothstep(0.8 * half_w, 0.55 * half_w, np.abs(jaw_v[:, 0]))
    throat = 1.0 - 0.75 * smoothstep(0.45 * half_w, 1.1 * half_w, np.abs(jaw_v[:, 0]))
    jaw_c = np.c_[np.asarray(CAVITY) * 1.2 * throat[:, None] * (1 - teeth_low[:, None])
                  + np.asarray(TEETH) * teeth_low[:, None], 0.1 + 0.5 * teeth_low].astype(np.float32)
    cavity_jaw = add(jaw_v, jaw_f, jaw_c)

    vertices = np.concatenate(parts_v)
    faces = np.concatenate(parts_f)
    colors = np.concatenate(parts_c).astype(np.float32)

    left, right = eyes
    feature_vertices = {}
    for name, fp in FEATURE_POINTS.items():
        if fp.landmark < 468:
            feature_vertices[name] = fp.landmark
        elif name == "3.5":
            feature_vertices[name] = left.front_vertex
        elif name == "3.6":
            feature_vertices[name] = right.front_vertex
        else:  # pragma: no cover - a new iris point in protocol would need a home here
            raise ValueError(f"feature point {name}: landmark {fp.landmark} is neither a mesh vertex nor a pupil")

    fapu = measure_fapus(vertices, feature_vertices)
    # Pivot of the head pose ("rotation around its center", Sec. VI): mid-height, at the back of
    # the face mask, so a nod or a turn keeps the face in the picture.
    head_centre = np.array([0.0, 0.5 * (skin_v[10][1] + skin_v[152][1]), skin_v[:, 2].min()])
    model = FaceModel(vertices, faces, colors, slice(0, n_skin), (left, right), cavity_back, cavity_jaw,
                      feature_vertices, fapu, head_centre)
    if open_eyes:
        # The canonical mesh is a mean face with half-lidded eyes; open them a little with the
        # model's own eyelid tables (FAPs 19-22 negative), then measure the FAPUs on that face.
        from .deformation import FaceRig
        rig = FaceRig(model, faps=(19, 20, 21, 22))
        opened = rig.deform({19: -OPEN_UPPER_LIDS, 20: -OPEN_UPPER_LIDS, 21: -OPEN_LOWER_LIDS, 22: -OPEN_LOWER_LIDS})
        model = dataclasses.replace(model, vertices=opened, fapu=measure_fapus(opened, feature_vertices))
    return model


def measure_fapus(vertices: np.ndarray, feature_vertices: dict[str, int]) -> dict[str, float]:
    """Table II (`protocol.vocabulary.fapus_from_points`) on the model's neutral face: centimetres per FAPU."""
    return fapus_from_points({name: vertices[feature_vertices[name]] for name in FAPU_POINTS})


@functools.lru_cache(maxsize=1)
def default_face_model() -> FaceModel:
    """The face model, built once per process (about 0.2 s)."""
    return build_face_model()
