"""FAP deformation of the face model: MPEG-4 facial animation tables as one sparse matrix.

Like the standard's facial animation tables (and the paper's Section VI), each FAP has

* a *trajectory* of its feature point as a function of the FAP amplitude: a lookup table
  of displacements at breakpoint amplitudes, linearly interpolated in between (straight
  lines for most FAPs; an arc for the jaw, which rotates, and for the eyelids, which slide
  over the eyeball);
* a *region*: the neighbouring vertices the feature point drags, with weights that fall
  off smoothly (raised cosine over an ellipsoid around the feature point), cut by masks
  that keep upper and lower lip, upper and lower lid, and left and right apart.

(what each FAP's region, trajectory and breakpoints are: one table, `fap_rules.FAP_RULES`).
The eyeballs (FAPs 23-26, from the residual layer) turn about their centres, their tables
holding each vertex's arc like the jaw's.

A vertex's displacement for one FAP is its weight times the trajectory (the jaw's table
holds each vertex's own arc).  Each linear piece of a table becomes one column of a
sparse matrix ``B`` (3n x K), so a whole frame's deformation is one product:

    vertices = neutral + (B @ f).reshape(n, 3)

where ``f`` holds, per column, how far the FAP's amplitude runs into that piece.
Amplitudes are the tables' own, in FAPU (`synthesizer.interpretation` turns the FAP values
both ends speak into them) and are turned into centimetres with this model's own FAPUs (`FaceModel.fapu`, Table II
measured on the model's neutral face).  Directions come from `protocol.vocabulary.FAPS`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from protocol.facs import USED_FAPS
from protocol.residual import EYEBALL_FAPS
from protocol.vocabulary import AXIS_INDEX, FAPS

from .face_model import (FaceModel, LEFT_EYE_LOWER, LEFT_EYE_UPPER, RIGHT_EYE_LOWER, RIGHT_EYE_UPPER, contour_y,
                         lip_line_y, smoothstep)
from .fap_rules import CORNER_KNEE, JAW_CORNER_HOLD, SQUEEZE_KNEES, FapRule, fap_rule

# Every FAP the face model animates: the expression model's and the eyeballs the residual layer turns.
ANIMATED_FAPS: tuple[int, ...] = tuple(sorted(set(USED_FAPS) | set(EYEBALL_FAPS)))


def fap_direction(fap: int) -> np.ndarray:
    """Unit vector of a FAP's positive direction in the face frame."""
    axis, sign = FAPS[fap].axis_sign  # type: ignore[misc]
    d = np.zeros(3)
    d[AXIS_INDEX[axis]] = sign
    return d


def fap_side(fap: int) -> str | None:
    """The half of the face a one-sided FAP moves, "left" or "right" (the face's own: its name
    says ``_l_`` / ``_r_``); None for a FAP on the midline."""
    name = FAPS[fap].name
    return "left" if "_l_" in name else "right" if "_r_" in name else None


@dataclass(frozen=True)
class Table:
    """One FAP's animation table: displacement fields at breakpoint amplitudes (FAPU).

    ``amplitudes`` (b,) sorted, contains 0; ``fields`` (b, len(vertices), 3) cm, zero at 0.
    Outside the breakpoints the end pieces extend linearly.
    """

    fap: int
    vertices: np.ndarray  # (m,) vertex indices the FAP moves
    amplitudes: np.ndarray
    fields: np.ndarray


def raised_cosine(vertices: np.ndarray, centre: np.ndarray, radii) -> np.ndarray:
    """1 at the centre, falling smoothly to 0 at the ellipsoid (radii (3,) cm); (n,) float."""
    d = np.linalg.norm((vertices - centre) / np.asarray(radii, float), axis=1)
    return np.where(d < 1.0, 0.5 * (1.0 + np.cos(np.pi * np.minimum(d, 1.0))), 0.0)


class FaceRig:
    """The animation tables of every used FAP on one `FaceModel`, and the matrix B built from them."""

    def __init__(self, model: FaceModel, faps: tuple[int, ...] = ANIMATED_FAPS):
        self.model = model
        self.faps = faps
        v = model.vertices
        self.n = len(v)
        skin = np.zeros(self.n, bool)
        skin[model.face_vertices] = True
        self._skin = skin.astype(float)
        self._x, self._y = v[:, 0], v[:, 1]
        mouth_half = 0.5 * (model.point("8.3")[0] - model.point("8.4")[0])
        # Signed height above the line between the lips; the border softens beyond the corners,
        # where the jaw's pull fades into the cheeks.
        s = self._y - lip_line_y(v, self._x)
        eps = 0.12 + 0.5 * np.maximum(np.abs(self._x) - mouth_half, 0.0)
        self.upper_lip = smoothstep(-eps, eps, s) * self._skin
        self.lower_lip = (1.0 - smoothstep(-eps, eps, s)) * self._skin
        self._areas = {"skin": self._skin, "upper_lip": self.upper_lip, "lower_lip": self.lower_lip}
        self.tables: dict[int, Table] = {}
        for fap in faps:
            self.tables[fap] = self._table(fap)
        self._build_matrix()

    # --- regions --------------------------------------------------------------------------
    def _side(self, fap: int) -> np.ndarray:
        """Soft mask of the face's half a left/right FAP belongs to (1 everywhere for the midline ones)."""
        side = fap_side(fap)
        if side == "left":
            return smoothstep(-0.25, 0.25, self._x)
        if side == "right":
            return smoothstep(0.25, -0.25, self._x)
        return np.ones(self.n)

    def _eye_contours(self, fap: int):
        left = fap_side(fap) == "left"
        return (LEFT_EYE_UPPER, LEFT_EYE_LOWER, self.model.eyes[0]) if left else \
            (RIGHT_EYE_UPPER, RIGHT_EYE_LOWER, self.model.eyes[1])

    def _lid_weights(self, fap: int, upper_lid: bool) -> np.ndarray:
        """Lid weights: each column of the lid moves in proportion to the opening there, so the
        whole lid margin meets the other lid when the centre does; fading away from the margin."""
        v = self.model.vertices
        up_c, low_c, eye = self._eye_contours(fap)
        yu, yl = contour_y(v, up_c, self._x), contour_y(v, low_c, self._x)
        xs = v[list(up_c), 0]
        inside = (self._x > xs.min()) & (self._x < xs.max())
        opening = np.where(inside, np.maximum(yu - yl, 0.0), 0.0)
        fp = self.model.feature_vertices[FAPS[fap].feature_point]  # type: ignore[index]
        column = opening / max(opening[fp], 1e-9)
        height = max(opening[fp], 1e-3)
        # Where between the margins a vertex sits (0 on the lower, 1 on the upper one); below the
        # lower margin it is < 0, above the upper > 1, whatever the local opening.
        t = (self._y - yl) / np.maximum(yu - yl, 1e-6)
        if upper_lid:
            d = self._y - yu  # above the upper margin
            reach = 1.6 * height + 0.35
            between = smoothstep(0.2, 0.9, t)
        else:
            d = yl - self._y  # below the lower margin
            reach = 1.2 * height + 0.25
            between = smoothstep(0.8, 0.1, t)
        fade = np.where(d <= 0, 1.0, 0.5 * (1 + np.cos(np.pi * np.clip(d / reach, 0, 1))))
        near = raised_cosine(v, eye.centre + [0, 0, eye.radius], [eye.radius * 1.6, eye.radius * 1.8, eye.radius * 1.5])
        w = np.clip(column, 0, 1.2) * fade * np.maximum(between, (d > 0)) * (near > 0) * self._skin
        return w

    def _weights(self, fap: int) -> np.ndarray:
        rule = fap_rule(fap)
        if rule.region in ("upper_lid", "lower_lid"):
            w = self._lid_weights(fap, upper_lid=rule.region == "upper_lid")
        else:
            w = self._blob_weights(fap, rule)
        fpi = self.model.feature_vertices[FAPS[fap].feature_point]  # type: ignore[index]
        if w[fpi] > 0:
            w = w / w[fpi]  # the feature point itself follows its trajectory exactly
        if rule.whole_lip is not None:
            w = np.minimum(w, 1.0)  # flat between the inner and outer lip points
        return w

    def _blob_weights(self, fap: int, rule: FapRule) -> np.ndarray:
        """A raised cosine around the feature point, cut to its side, above the lids, to its area."""
        v = self.model.vertices
        c = self.model.point(FAPS[fap].feature_point)  # type: ignore[arg-type]
        if rule.whole_lip is not None:
            c = 0.5 * (c + self.model.point(rule.whole_lip))
        if rule.midline_fade is None:
            side = self._side(fap)
        else:
            side = smoothstep(0.0, rule.midline_fade, self._x if fap_side(fap) == "left" else -self._x)
        w = raised_cosine(v, c, rule.radii) * side
        if rule.above_lids:
            lid_top = contour_y(v, self._eye_contours(fap)[0], self._x)
            w = w * smoothstep(lid_top + 0.15, lid_top + 0.75, self._y)
        return w * self._areas[rule.area]

    # --- trajectories -----------------------------------------------------------------------
    def trajectory(self, fap: int, amplitudes: np.ndarray) -> np.ndarray:
        """Feature-point displacement (len(amplitudes), 3) cm at these amplitudes (FAPU): the table's rows."""
        a = np.asarray(amplitudes, float)
        unit = self.model.fapu[FAPS[fap].fapu]  # type: ignore[index]
        d = fap_direction(fap)
        line = a[:, None] * unit * d[None]
        shape = self._TRAJECTORIES[fap_rule(fap).trajectory]
        return line if shape is None else shape(self, fap, a, unit, d, line)

    def _lid_arc(self, fap, a, unit, d, out):
        # The lid margin slides over the eyeball: its depth follows a circle about the ball centre.
        p = self.model.point(FAPS[fap].feature_point)  # type: ignore[arg-type]
        eye = self._eye_contours(fap)[2]
        rel = p - eye.centre
        rho = np.hypot(rel[1], rel[2])
        y = rel[1] + out[:, 1]
        z = np.sqrt(np.maximum(rho ** 2 - np.clip(y, -rho, rho) ** 2, 0.0))
        out[:, 2] = z - rel[2]
        return out

    def _squeeze(self, fap, a, unit, d, out):
        # Brows drawn together stop short of each other: the table saturates (its own limit,
        # like the paper's measured tables), linear up to SQUEEZE_KNEES[0] ES.
        k0, k1 = SQUEEZE_KNEES
        sat = np.where(a <= k0, a, np.where(a <= k1, k0 + 0.5 * (a - k0), k0 + 0.5 * (k1 - k0) + 0.1 * (a - k1)))
        return sat[:, None] * unit * d[None]

    def _corner_stretch(self, fap, a, unit, d, out):
        out[:, 2] = -0.35 * np.abs(out[:, 0])  # a stretched corner wraps back around the face
        return out

    def _corner_raise(self, fap, a, unit, d, out):
        # A mouth corner rises freely at first, then against the cheek: the table's slope
        # halves beyond CORNER_KNEE MNS (a large learned f_max would otherwise fold the skin).
        sat = np.where(np.abs(a) <= CORNER_KNEE, a, np.sign(a) * (CORNER_KNEE + 0.5 * (np.abs(a) - CORNER_KNEE)))
        out = sat[:, None] * unit * d[None]
        out[:, 2] = -0.15 * np.abs(out[:, 1])
        return out

    def _cheek_lift(self, fap, a, unit, d, out):
        out[:, 2] = 0.25 * out[:, 1]  # a lifted cheek bulges forward
        return out

    def _jaw_rotation(self, amplitudes: np.ndarray):
        """Angles (about +x through the jaw pivot) that drop the chin (2.1) by amplitude * MNS exactly."""
        m = self.model
        pivot = np.array([0.0, m.point("9.15")[1] - 0.5, m.vertices[m.face_vertices, 2].min() - 1.5])
        rel = m.point("2.1") - pivot
        thetas = np.linspace(0, np.radians(40), 2001)
        drop = -(rel[1] * (np.cos(thetas) - 1) - rel[2] * np.sin(thetas))  # chin y decrease
        target = np.asarray(amplitudes, float) * m.fapu["MNS"]
        return pivot, np.interp(target, drop, thetas)

    def _jaw_table(self, fap: int, amps: np.ndarray) -> Table:
        """The jaw rotates: each vertex of the lower lip, chin and jaw plate holds its own arc.

        The mouth corners go only part of the way (real ones drop about 40% of the lower lip's
        drop when the jaw opens, measured on video_dev): the cheeks hold them."""
        m = self.model
        half = 0.5 * (m.point("8.3")[0] - m.point("8.4")[0])
        w = self.lower_lip * (1.0 - JAW_CORNER_HOLD * smoothstep(0.3 * half, 1.1 * half, np.abs(self._x)))
        w[m.cavity_jaw] = 1.0
        idx = np.flatnonzero(w > 1e-4)
        pivot, thetas = self._jaw_rotation(amps)
        rel = m.vertices[idx] - pivot
        fields = []
        for t in thetas:
            c, s = np.cos(t), np.sin(t)
            rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
            fields.append(w[idx, None] * (rel @ rot.T - rel))
        return Table(fap, idx, amps, np.asarray(fields))

    def _eyeball_table(self, fap: int, amps: np.ndarray) -> Table:
        """An eyeball turns about its centre: yaw (23/24, + toward the face's left) about the
        vertical axis, pitch (25/26, + down) about the horizontal one; each vertex of the ball
        holds its own arc, linear between breakpoints."""
        eye = self._eye_contours(fap)[2]
        idx = np.arange(eye.vertices.start, eye.vertices.stop)
        rel = self.model.vertices[idx] - eye.centre
        yaw = FAPS[fap].name.startswith("yaw")
        fields = []
        for a in amps * self.model.fapu["AU"]:
            c, s = np.cos(a), np.sin(a)
            rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) if yaw else np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
            fields.append(rel @ rot.T - rel)
        return Table(fap, idx, amps, np.asarray(fields))

    def _table(self, fap: int) -> Table:
        rule = fap_rule(fap)
        if rule.breakpoints is not None:
            amps = np.array(rule.breakpoints, dtype=float)
        else:
            amps = np.array([-1024.0, 0.0, 1024.0] if FAPS[fap].bidirectional else [0.0, 1024.0])
        if rule.region == "jaw":
            return self._jaw_table(fap, amps)
        if rule.region == "eyeball":
            return self._eyeball_table(fap, amps)
        w = self._weights(fap)
        idx = np.flatnonzero(w > 1e-4)
        traj = self.trajectory(fap, amps)
        return Table(fap, idx, amps, w[idx][None, :, None] * traj[:, None, :])

    # FapRule.trajectory -> the shape that bends the straight line (None: it stays straight).
    _TRAJECTORIES = {"line": None, "lid_arc": _lid_arc, "squeeze": _squeeze, "corner_stretch": _corner_stretch,
                     "corner_raise": _corner_raise, "cheek_lift": _cheek_lift}

    # --- the matrix ---------------------------------------------------------------------------
    def _build_matrix(self) -> None:
        rows, cols, vals = [], [], []
        col_fap, lo, hi = [], [], []
        k = 0
        for j, fap in enumerate(self.faps):
            t = self.tables[fap]
            a = t.amplitudes
            unidirectional = FAPS[fap].bidirectional is False
            for b in range(len(a) - 1):
                slope = (t.fields[b + 1] - t.fields[b]) / (a[b + 1] - a[b])  # (m, 3) cm per FAPU
                # End pieces run on (extrapolate); a unidirectional FAP ignores negative values.
                piece_lo = -np.inf if b == 0 and not unidirectional else a[b]
                piece_hi = np.inf if b == len(a) - 2 else a[b + 1]
                r = (3 * t.vertices[:, None] + np.arange(3)[None]).ravel()
                nz = slope.ravel() != 0
                rows.append(r[nz])
                cols.append(np.full(nz.sum(), k))
                vals.append(slope.ravel()[nz])
                col_fap.append(j)
                lo.append(piece_lo)
                hi.append(piece_hi)
                k += 1
        self.B = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                               shape=(3 * self.n, k))
        self._col_fap = np.asarray(col_fap)
        self._lo, self._hi = np.asarray(lo), np.asarray(hi)
        self._base = np.clip(0.0, self._lo, self._hi)
        self._fap_index = {f: i for i, f in enumerate(self.faps)}
        self._neutral_flat = self.model.vertices.ravel().copy()

    def piece_vector(self, fap_values: Mapping[int, float] | np.ndarray) -> np.ndarray:
        """f: how far each FAP's amplitude runs into each linear piece of its table, (K,)."""
        if isinstance(fap_values, Mapping):
            a = np.zeros(len(self.faps))
            for fap, value in fap_values.items():
                i = self._fap_index.get(int(fap))
                if i is not None:
                    a[i] = value
        else:
            a = np.asarray(fap_values, float)
            if a.shape != (len(self.faps),):
                raise ValueError(f"expected {len(self.faps)} FAP values in {self.faps} order, got shape {a.shape}")
        return np.clip(a[self._col_fap], self._lo, self._hi) - self._base

    def deform(self, fap_values: Mapping[int, float] | np.ndarray) -> np.ndarray:
        """(n, 3) float64 vertices of the face with these FAP values (FAPU), frontal pose."""
        return (self._neutral_flat + self.B @ self.piece_vector(fap_values)).reshape(self.n, 3)

    def deformer_for(self, vertices: np.ndarray):
        """`deform` for these vertices alone: ``f(fap_values) -> (len(vertices), 3)``, bit for bit the
        same rows as ``deform(fap_values)[vertices]`` (the same rows of the same sparse map, summed
        in the same order)."""
        rows = (3 * np.asarray(vertices)[:, None] + np.arange(3)[None]).ravel()
        neutral, b = self._neutral_flat[rows], self.B[rows]
        return lambda fap_values: (neutral + b @ self.piece_vector(fap_values)).reshape(-1, 3)

    def columns(self) -> list[tuple[int, float, float]]:
        """(FAP number, lo, hi) of each column of B: ``piece_vector`` holds, per column,
        clip(value, lo, hi) - clip(0, lo, hi) (lo may be -inf, hi +inf: the end pieces run on)."""
        return [(self.faps[j], float(lo), float(hi)) for j, lo, hi in zip(self._col_fap, self._lo, self._hi)]

    @property
    def jaw_pivot(self) -> np.ndarray:
        """(3,) the point the jaw table's arcs turn about (the hinge), face frame, cm."""
        return self._jaw_rotation(np.zeros(1))[0]


def rotate_head(vertices: np.ndarray, rotation: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Rotate the whole head (eyes and mouth cavity included) about its centre: (n, 3) -> (n, 3)."""
    return (vertices - centre) @ np.asarray(rotation).T + centre
