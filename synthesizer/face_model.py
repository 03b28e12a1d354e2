"""The generic 3D face the synthesizer animates: mesh, colours, eyes, mouth cavity, FAPUs.

This module is what the face is (`FaceModel`) and the landmark contours it is built and deformed
along.  `face_build` builds it in the steps below, and `face_cache` keeps a built face on disk, so a
process that renders reads it (`default_face_model`) without importing what a build needs.

The face is built from the tracker's 468-vertex canonical face mesh (`protocol.canonical_face`, the same one the analyzer's pose uses), so the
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

import functools
from dataclasses import dataclass, field

import numpy as np

from protocol.vocabulary import FAPU_POINTS, fapus_from_points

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


def measure_fapus(vertices: np.ndarray, feature_vertices: dict[str, int]) -> dict[str, float]:
    """Table II (`protocol.vocabulary.fapus_from_points`) on the model's neutral face: centimetres per FAPU."""
    return fapus_from_points({name: vertices[feature_vertices[name]] for name in FAPU_POINTS})


@functools.lru_cache(maxsize=1)
def default_face_model() -> FaceModel:
    """The face model, once per process: read from the cache of built faces, else built and cached
    (`face_cache.cached_or_built`)."""
    from .face_cache import cached_or_built

    return cached_or_built()
