"""FAP measures (Table III) in FAPU from pose-free points, with "missing" where points are unreliable.

For every measure of `protocol.facs.MEASURES` with measured=True (or of `EXTRA_MEASURES`, which the
stills' direct reading alone reads, with ``keys=EXTRA_KEYS``):

    value = sign * ((p[point] - p[reference])[axis] - neutral_value) / FAPU

computed for all measures at once with index arrays (no per-frame Python loop over
points).  A measure is missing (None), not zero, when this frame cannot be trusted for it:
* a landmark it uses is outside the image (the landmarker then guesses);
* the head is turned so far that the side it sits on faces away (|yaw| beyond
  ``side_limit_deg``: the far side's points slide along the silhouette);
* the pose is beyond ``max_pose_deg`` in yaw or pitch (the paper's tracker allows ~±40°;
  past that Eq. 4 divides by a near-singular 2x2 and every measure is noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol.canonical_face import load_canonical_face
from analyzer.fapu import NeutralFace
from analyzer.pose import Pose
from protocol.facs import EXTRA_MEASURES, MEASURED_KEYS, MEASURES
from protocol.feature_points import landmark
from protocol.vocabulary import AXIS_INDEX

_MIDLINE_CM = 0.3  # canonical |x| below this: on the midline, visible from both sides


@dataclass(frozen=True)
class ReliabilityLimits:
    side_limit_deg: float = 40.0
    max_pose_deg: float = 55.0


class FapExtractor:
    """Measures against one neutral face. `measure(points, pose, in_frame)` -> {key: float | None}."""

    def __init__(self, neutral: NeutralFace, limits: ReliabilityLimits = ReliabilityLimits(),
                 keys: tuple[str, ...] = MEASURED_KEYS):
        self.keys = keys
        self.limits = limits
        ms = [MEASURES[k] if k in MEASURES else EXTRA_MEASURES[k] for k in keys]
        self._point = np.array([landmark(m.point) for m in ms], dtype=np.intp)
        self._ref = np.array([landmark(m.reference) for m in ms], dtype=np.intp)
        self._axis = np.array([AXIS_INDEX[m.axis] for m in ms], dtype=np.intp)
        self._sign = np.array([m.sign for m in ms], dtype=np.float64)
        self._fapu = np.array([neutral.fapus[m.fapu] for m in ms], dtype=np.float64)
        self._neutral = self.raw(neutral.points)
        canon_x = load_canonical_face().vertices[:, 0]
        side = lambda idx: np.sign(np.where(np.abs(canon_x[idx]) < _MIDLINE_CM, 0.0, canon_x[idx]))  # noqa: E731
        # +1: uses a point on the face's left, -1: on its right (a measure never mixes sides).
        self._left = (side(self._point) > 0) | (side(self._ref) > 0)
        self._right = (side(self._point) < 0) | (side(self._ref) < 0)
        self.neutral = neutral

    def raw(self, points: np.ndarray) -> np.ndarray:
        """(K,) the signed distances (p[point] - p[reference])[axis], model units."""
        return points[self._point, self._axis] - points[self._ref, self._axis]

    def values(self, points: np.ndarray) -> np.ndarray:
        """(K,) every measure in FAPU, no reliability check."""
        return self._sign * (self.raw(points) - self._neutral) / self._fapu

    def reliable(self, pose: Pose, in_frame: np.ndarray | None = None) -> np.ndarray:
        """(K,) bool: which measures this frame's pose and landmarks allow."""
        ok = np.ones(len(self.keys), dtype=bool)
        if in_frame is not None:
            ok &= in_frame[self._point] & in_frame[self._ref]
        if abs(pose.yaw) > self.limits.max_pose_deg or abs(pose.pitch) > self.limits.max_pose_deg:
            ok[:] = False
        # yaw > 0 turns the nose toward the face's own left: its left side turns away.
        if pose.yaw > self.limits.side_limit_deg:
            ok &= ~self._left
        elif pose.yaw < -self.limits.side_limit_deg:
            ok &= ~self._right
        return ok

    def measure(self, points: np.ndarray, pose: Pose, in_frame: np.ndarray | None = None) -> dict[str, float | None]:
        vals = self.values(points)
        ok = self.reliable(pose, in_frame)
        return {k: (float(v) if good else None) for k, v, good in zip(self.keys, vals, ok)}
