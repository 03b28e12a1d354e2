"""The person's calm face, estimated as the session goes: per-FAP zero points on the first faces.

Without a neutral photo, a video session is measured against a *reference*: the first few
faces (`analyzer.neutral.NeutralCollector`; it fixes the 3D shape model, the FAPUs and the
first guess of every zero point).  Nothing says those faces are calm - the person may start
talking or smiling, the landmarker's first frames jitter - so `CalmZeroPoints` keeps
estimating, per FAP, where that person's face rests, and the analyzer measures every frame
against that estimate: FAP = value against the reference - zero point.

How (per measured FAP, in FAPU of the reference):

* every frame's value against the reference enters a histogram (2-FAPU bins), weighted by
  the time it covers (seconds), times `EXPRESSIVE_WEIGHT` (0.1) when the analysis end reads
  an expression (largest of the six probabilities > 0.35, the project's "reads as neutral"),
  so a held smile cannot become the neutral (d0: 1 s calm, 2 s smile);
* the reference itself is worth `PRIOR_S` (5) seconds of calm at zero: a short expressive
  episode cannot move the estimate, a session that *started* with an expression is
  corrected once the person has been calm for longer than that;
* the histogram forgets with a half-life of `HALF_LIFE_S` (60 s), prior included, so a slow
  change (head re-seated, light, glasses) is followed;
* the zero point of a two-sided FAP (brows, lip corners, lips: an expression moves it either
  way) is the maximum of a redescending M-estimator over that histogram, sum_b h_b log(1 +
  C exp(-(b - z)^2 / 2 s^2)), s = `KERNEL_FAPU`: the centre of the densest cluster, unmoved
  by expressions far away (each far frame adds a constant).  OpenFace 2 uses a running
  median for the same job; a median moves with every expression frame, this only with a
  cluster that outweighs the calm one;
* the jaw (3) and the upper eyelids (19, 20) rest at one end of their range (mouth closed,
  eyes open) and leave it for seconds at a time when the person talks, blinks or shuts the
  eyes (video_dev d3, d7: eyes closed for several seconds, d18: jaw dropped), so their zero
  point is the `LOW_QUANTILE` (25th percentile) of the same histogram instead of its mode;
* it is recomputed every `UPDATE_S` (0.5 s) and moves toward the new estimate by at most
  `MAX_RATE_FAPU_S` per second, so a correction shows as a short glide, not a jump.

Without the model (``--no-model``) every frame counts as calm.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from protocol.facs import MEASURED_KEYS, MEASURES

CALM_MAX = 0.35
EXPRESSIVE_WEIGHT = 0.1
PRIOR_S = 5.0
HALF_LIFE_S = 60.0
LOW_QUANTILE = 0.25
ONE_SIDED = ("3", "19", "20")  # rest at one end of their range: mouth closed, eyes open
UPDATE_S = 0.5
MAX_RATE_FAPU_S = 200.0
KERNEL_FAPU = 8.0
BIN_FAPU = 2.0
RANGE_FAPU = 1024.0  # a zero point further than this from the reference is not a calm face
_OUTLIER_RATIO = 100.0  # C: a calm frame's kernel peak against the broad expression density
_MAX_FRAME_S = 0.2  # a gap longer than this counts as this (a paused stream adds no evidence)


def reads_calm(probabilities: np.ndarray | None) -> bool:
    """Does the analysis end read the frame as calm (no model: every frame does)?"""
    return probabilities is None or float(np.max(probabilities)) <= CALM_MAX


class CalmZeroPoints:
    """Zero points (FAPU against the reference) of the base measures; opposite variants follow."""

    def __init__(self):
        self.keys = tuple(k for k in MEASURED_KEYS if not MEASURES[k].opposite)
        self._opposite = {k: f"{k}_" for k in self.keys if f"{k}_" in MEASURES}
        n_bins = int(round(2 * RANGE_FAPU / BIN_FAPU)) + 1
        self._centres = (np.arange(n_bins) - (n_bins - 1) / 2) * BIN_FAPU
        self._hist = np.zeros((len(self.keys), n_bins))
        self._hist[:, (n_bins - 1) // 2] = PRIOR_S  # the reference, worth PRIOR_S seconds of calm
        self._one_sided = np.array([k in ONE_SIDED for k in self.keys])
        half = int(math.ceil(4 * KERNEL_FAPU / BIN_FAPU))
        d = np.arange(-half, half + 1) * BIN_FAPU
        self._kernel = np.log1p(_OUTLIER_RATIO * np.exp(-0.5 * (d / KERNEL_FAPU) ** 2))
        self.zero = np.zeros(len(self.keys))
        self.calm_frames = 0  # frames read as calm so far
        self.frames = 0
        self._last_update: float | None = None
        self._last_time: float | None = None

    # ---- per frame ------------------------------------------------------------------------
    def correct(self, faps: Mapping[str, float | None]) -> dict[str, float | None]:
        """The frame's FAPs against the current calm estimate (missing values stay missing)."""
        out = dict(faps)
        for k, z in zip(self.keys, self.zero):
            if out.get(k) is not None:
                out[k] = out[k] - z
            o = self._opposite.get(k)
            if o is not None and out.get(o) is not None:
                out[o] = out[o] + z
        return out

    def observe(self, faps: Mapping[str, float | None], timestamp_s: float, calm: bool) -> None:
        """Feed one frame's FAPs against the *reference* and whether it read as calm (`reads_calm`)."""
        dt = _MAX_FRAME_S if self._last_time is None else min(max(timestamp_s - self._last_time, 0.0), _MAX_FRAME_S)
        weight = dt * (1.0 if calm else EXPRESSIVE_WEIGHT)
        self.frames += 1
        self.calm_frames += int(calm)
        self._decay(timestamp_s)
        values = np.array([faps.get(k) for k in self.keys], dtype=float)  # a missing FAP: nan
        rows = np.flatnonzero(np.isfinite(values))
        bins = np.rint((np.clip(values[rows], -RANGE_FAPU, RANGE_FAPU) - self._centres[0]) / BIN_FAPU).astype(int)
        self._hist[rows, bins] += weight  # one bin per key: no index repeats
        if self._last_update is None or timestamp_s - self._last_update >= UPDATE_S:
            elapsed = UPDATE_S if self._last_update is None else timestamp_s - self._last_update
            self._move_toward(self.estimate(), elapsed)
            self._last_update = timestamp_s

    # ---- the estimate -----------------------------------------------------------------------
    def estimate(self) -> np.ndarray:
        """(n_keys,) the M-estimate of every zero point from the histogram (current zero where empty)."""
        score = self._scores()
        best = score.argmax(axis=1)
        out = self._centres[best].copy()
        inner = (best > 0) & (best < score.shape[1] - 1)
        rows = np.flatnonzero(inner)
        left, mid, right = score[rows, best[rows] - 1], score[rows, best[rows]], score[rows, best[rows] + 1]
        curve = left - 2 * mid + right
        shift = np.where(curve < 0, 0.5 * (left - right) / np.where(curve < 0, curve, -1.0), 0.0)
        out[rows] += np.clip(shift, -0.5, 0.5) * BIN_FAPU  # parabolic peak within the bin
        cumulative = np.cumsum(self._hist[self._one_sided], axis=1)
        low = (cumulative >= LOW_QUANTILE * cumulative[:, -1:]).argmax(axis=1)
        out[self._one_sided] = self._centres[low]
        empty = self._hist.sum(axis=1) <= 0
        out[empty] = self.zero[empty]
        return out

    def _scores(self) -> np.ndarray:
        """(n_keys, n_bins) the M-estimator's objective at every bin: the histogram correlated with
        the kernel, zero beyond its ends.  numpy's windows, not scipy.ndimage.correlate1d: the same
        sums, and the analyzer's start no longer imports scipy.ndimage (0.26 s of its ~2 s)."""
        half = len(self._kernel) // 2
        padded = np.pad(self._hist, ((0, 0), (half, half)))
        return sliding_window_view(padded, len(self._kernel), axis=1) @ self._kernel

    def offsets(self) -> dict[str, float]:
        return {k: round(float(z), 2) for k, z in zip(self.keys, self.zero)}

    def _move_toward(self, target: np.ndarray, elapsed_s: float) -> None:
        step = MAX_RATE_FAPU_S * max(elapsed_s, 0.0)
        self.zero = self.zero + np.clip(target - self.zero, -step, step)

    def _decay(self, timestamp_s: float) -> None:
        if self._last_time is not None and timestamp_s > self._last_time:
            self._hist *= 0.5 ** ((timestamp_s - self._last_time) / HALF_LIFE_S)
        self._last_time = timestamp_s
