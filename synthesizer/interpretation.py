"""FAP values as the analyzer measures them -> the amplitudes the face model's tables take.

The FAP values both ends speak are the analyzer's measures (`protocol.facs.MEASURES`): each a
feature point's displacement against a reference.  The face model's tables move feature
points, and on the mouth one table moves the points of others: the jaw (FAP 3) rotates the
lower lip (8.2), the chin boss (2.10) and the lip corners down with it, while the measured
FAP 5, 16, 18, 59 and 60 already include what the jaw did to them.  Feeding the values
straight in would drop the lower lip twice when a person opens their mouth.  So, measured on
the rig itself (``J``: the measured FAP change per unit of each table, on the neutral face):

* the jaw makes all of the lower lip's drop: ``a_3`` is the jaw amplitude whose table drops
  the lower lip by ``max(0, -y)``, where ``y``, the lower lip's measured height, is the lower of
  FAP 5 and -(FAP 3 + FAP 4) (the two agree for a measured face; the expression model rebuilds
  them apart).  The jaw turns, so what it does to each mouth measure is tabulated along its
  amplitude (`JAW_GRID`) and interpolated, not taken as a slope;
* every other mouth FAP gets what is left once the jaw has moved it: ``J a = m - jaw(a_3)``
  solved for the rest, ``J`` their (linear) tables' slopes;
* the lids meet and never cross: an upper lid closes at most to where the lower lid is,
  ``a_19 <= 1024 - a_21`` (IRISD: 1024 is the neutral eye's opening), and within
  `CLOSED_GAP` of it the eye is shut (the landmarker's lids stop a hair apart on a blink).

Other FAPs pass through unchanged (their tables move only their own point).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from protocol.facs import MEASURES
from protocol.vocabulary import AXIS_INDEX, FAPU_DIVISOR

from .deformation import FaceRig
from .face_model import FaceModel

MOUTH = (3, 4, 5, 16, 17, 18, 53, 54, 59, 60)  # the FAPs the jaw's table moves the points of
_LIDS = ((19, 21), (20, 22))  # (upper, lower) of the left and the right eye
_PROBE = 100.0  # FAPU: inside every mouth table's first piece
JAW_GRID = np.linspace(0.0, 2048.0, 65)  # MNS: jaw amplitudes its effect on the mouth is tabulated at
CLOSED_GAP = 64.0  # IRISD: an eye open less than this (6% of its neutral opening) is closed


def measure_faps(face: FaceModel, vertices: np.ndarray, faps: tuple[int, ...]) -> np.ndarray:
    """(len(faps),) the analyzer's measures (`protocol.facs.MEASURES`, FAPU) of a deformed face."""
    moved = vertices - face.vertices
    out = []
    for n in faps:
        m = MEASURES[str(n)]
        axis = AXIS_INDEX[m.axis]
        d = moved[face.feature_vertices[m.point], axis] - moved[face.feature_vertices[m.reference], axis]
        out.append(m.sign * d / face.fapu[m.fapu])
    return np.array(out)


def measure_jacobian(rig: FaceRig, faps: tuple[int, ...] = MOUTH) -> np.ndarray:
    """(len(faps), len(faps)): the measured FAP i's change per unit of table j, on the rig."""
    return np.column_stack([measure_faps(rig.model, rig.deform({fap: _PROBE}), faps) / _PROBE for fap in faps])


class FapInterpreter:
    """``interpreter(fap_values) -> table amplitudes`` for one rig (its J measured once)."""

    def __init__(self, rig: FaceRig):
        self.rig = rig
        self.jacobian = measure_jacobian(rig)
        i3, i5 = MOUTH.index(3), MOUTH.index(5)
        rest = [i for i in range(len(MOUTH)) if i != i3]
        self._rest = rest
        # Row 3 (the lips' separation) is rows 4 and 5 over again: it is the jaw's rule instead.
        self._solve = np.linalg.inv(self.jacobian[np.ix_(rest, rest)])
        # (grid, rest): what the jaw alone does to every other mouth measure along its amplitude.
        self._jaw_effect = np.array([measure_faps(rig.model, rig.deform({3: a}), MOUTH)[rest] for a in JAW_GRID])
        self._lip_drop = -self._jaw_effect[:, rest.index(i5)]  # increasing: the lower lip's drop
        if np.any(np.diff(self._lip_drop) <= 0):
            raise ValueError("the jaw table must drop the lower lip further the more it opens")

    def describe(self) -> dict:
        """This reading as plain numbers (JSON-able), for a receiver that cannot run this code (the
        browser viewer): `__call__` is exactly these steps on these numbers."""
        return {
            "mouth": list(MOUTH), "jaw": 3, "lower_lip": 5, "upper_lip": 4,
            "rest": [MOUTH[i] for i in self._rest],
            "solve": self._solve.tolist(),  # (rest, rest): amplitudes = solve @ (targets - jaw effect)
            "jaw_grid": JAW_GRID.tolist(),
            "lip_drop": self._lip_drop.tolist(),  # along jaw_grid: increasing
            "jaw_effect": self._jaw_effect.T.tolist(),  # (rest, grid)
            "lids": [list(pair) for pair in _LIDS], "shut": FAPU_DIVISOR, "closed_gap": CLOSED_GAP,
        }

    def __call__(self, fap_values: Mapping[int, float]) -> dict[int, float]:
        out = dict(fap_values)
        m = np.array([float(fap_values.get(n, 0.0)) for n in MOUTH])
        lower_lip = min(m[MOUTH.index(5)], -(m[MOUTH.index(3)] + m[MOUTH.index(4)]))
        jaw = float(np.interp(max(0.0, -lower_lip), self._lip_drop, JAW_GRID))
        targets = m[self._rest].copy()
        targets[self._rest.index(MOUTH.index(5))] = lower_lip
        jaw_effect = np.array([np.interp(jaw, JAW_GRID, column) for column in self._jaw_effect.T])
        rest = self._solve @ (targets - jaw_effect)
        out[3] = jaw
        out.update((MOUTH[i], float(a)) for i, a in zip(self._rest, rest))
        for upper, lower in _LIDS:
            if upper in out:
                shut = FAPU_DIVISOR - out.get(lower, 0.0)  # where the upper lid meets the lower one
                out[upper] = shut if out[upper] > shut - CLOSED_GAP else out[upper]
        return out
