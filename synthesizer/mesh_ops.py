"""Operations on a triangle mesh as plain arrays, the steps `synthesizer.face_model` builds the face with.

Vertices are (n, 3) float64, faces (m, 3) int64 vertex indices, per-vertex fields (n,) or (n, k) float;
each function returns new arrays and leaves its arguments as they are.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import trimesh
from matplotlib.path import Path as PolygonPath
from scipy.spatial import cKDTree


def remove_filling(triangles: np.ndarray, loops: list[tuple[int, ...]]) -> np.ndarray:
    """Drop triangles whose three corners all lie on one opening's contour (they fill the hole)."""
    keep = np.ones(len(triangles), bool)
    for loop in loops:
        on = np.isin(triangles, np.asarray(loop)).all(axis=1)
        keep &= ~on
    return triangles[keep]


def inside_polygon(points_xy: np.ndarray, polygon_xy: np.ndarray) -> np.ndarray:
    """(n,) bool: which (n, 2) points lie inside the (k, 2) polygon."""
    return PolygonPath(polygon_xy).contains_points(points_xy)


def smooth_field(values: np.ndarray, faces: np.ndarray, n: int, rounds: int) -> np.ndarray:
    """Average a per-vertex field with its neighbours a few times (soft region borders)."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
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


def flat_grid(x0: float, x1: float, y0: float, y1: float, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat (nx x ny) vertex grid in xy, triangles facing +z."""
    xs, ys = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny))
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)]
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    return v, faces


def behind_surface(plate: np.ndarray, skin: np.ndarray, depth: float) -> np.ndarray:
    """Give each plate vertex the z of the nearest skin vertex (in xy) minus depth: it follows the face inside."""
    tree = cKDTree(skin[:, :2])
    _, nearest = tree.query(plate[:, :2], k=6)
    out = plate.copy()
    out[:, 2] = skin[nearest, 2].mean(axis=1) - depth
    return out
