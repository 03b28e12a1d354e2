"""The synthesis end (Eqs. 8-11): the received P(Theta) -> FAP intensities -> FAP amplitudes.

Given only P(Theta | e), each FAP's distribution is P(X_j | e) = sum_theta P(X_j | theta)
P(theta | e) (Eq. 10 with Theta' = Theta, the channel being lossless): a fixed linear map of
the six probabilities, precompiled once per model.

"True" of a 3-level FAP node: we use the expected level on a 0..1 scale,
P(X_j = true | e) := (P(middle) + 2 P(high)) / 2 = E[level] / 2. The paper's synthesis nodes
are binary; with our shared 3-level nodes, "level != low" would make a jaw drop (AU26,
middle) and a mouth stretch (AU27, high) equally "true". The expected level keeps that
difference, is still linear in P(Theta), and lies in [0, 1] like a probability.

Eq. 11: f = (p_c - p_n) / (p_a - p_n) * f_max, with p_n = P(true | uniform Theta = neutral),
p_a = P(true | Theta = the dominant expression), f_max per FAP per expression (model JSON);
f = 0 when p_c <= p_n, and 0 when the dominant expression barely moves the FAP
(p_a - p_n < MIN_SPAN): dividing by a near-zero span would turn the small rise that *other*
expressions give the FAP into a full f_max (seen: P(fear) = 0.32 dominant on a neutral face,
fear's FAP-3 span 0.0099, and the jaw dropped wide open); clamped to [0, f_max].
"""

from __future__ import annotations

import numpy as np

from protocol.facs import MEASURES, USED_FAPS
from protocol.model.model import ExpressionModel

_INTENSITY = np.array([0.0, 0.5, 1.0])  # E[level] / 2
MIN_SPAN = 0.02  # p_a - p_n below this: the FAP does not move with the expression (Eq. 11 guard, Table VI)
_ROUNDING = 1e-12  # p_c - p_n below this is float rounding of "equal"


class FapSynthesizer:
    def __init__(self, model: ExpressionModel):
        self.model = model
        self.measure_keys = model.measure_keys
        # (6, n_fap): P(X_j = true | Theta = theta), the apex intensities p_a per expression.
        self.apex = model.compiled.fap_given_theta @ _INTENSITY
        self.neutral = self.apex.mean(axis=0)  # p_n: uniform Theta
        self.f_max = model.f_max  # (6, n_fap)
        self.span = self.apex - self.neutral
        # Signed MPEG-4 FAPs: value = amp(k) - amp(k_) where an opposite variant exists.
        self.fap_numbers = USED_FAPS
        self._combine = np.zeros((len(self.measure_keys), len(self.fap_numbers)))
        for j, k in enumerate(self.measure_keys):
            m = MEASURES[k]
            self._combine[j, self.fap_numbers.index(m.fap)] = -1.0 if m.opposite else 1.0

    # ---- one frame --------------------------------------------------------------------
    def probabilities(self, p_theta) -> np.ndarray:
        """P(X_j = true | e) for every FAP node, (n_fap,) in `measure_keys` order."""
        return _check(p_theta, 1) @ self.apex

    def amplitudes(self, p_theta) -> dict[str, float]:
        """Eq. 11 amplitude (FAPU, >= 0) of every FAP measure, by MEASURES key."""
        return dict(zip(self.measure_keys, self.amplitudes_many(_check(p_theta, 1)[None])[0].tolist()))

    def fap_values(self, p_theta) -> dict[int, float]:
        """Signed MPEG-4 FAP values in FAPU by FAP number (e.g. 31 = amp(31) - amp(31_))."""
        return dict(zip(self.fap_numbers, self.fap_values_many(_check(p_theta, 1)[None])[0].tolist()))

    # ---- many frames (n, 6) -----------------------------------------------------------
    def probabilities_many(self, p_theta) -> np.ndarray:
        return _check(p_theta, 2) @ self.apex

    def amplitudes_many(self, p_theta) -> np.ndarray:
        """(n, n_fap) amplitudes in FAPU."""
        p = _check(p_theta, 2)
        p_c = p @ self.apex
        dominant = p.argmax(axis=1)
        span = self.span[dominant]
        f_max = self.f_max[dominant]
        ok = span >= MIN_SPAN
        rise = p_c - self.neutral
        rise = np.where(rise > _ROUNDING, rise, 0.0)  # p_c <= p_n (up to float rounding) -> 0
        ratio = np.where(ok, rise / np.where(ok, span, 1.0), 0.0)
        return np.clip(ratio, 0.0, 1.0) * f_max

    def fap_values_many(self, p_theta) -> np.ndarray:
        """(n, n_faps) signed FAP values, columns in `fap_numbers` order."""
        return self.amplitudes_many(p_theta) @ self._combine

    # ---- for receivers in other languages --------------------------------------------
    def describe(self) -> dict:
        """This map as plain numbers (JSON-able), for a receiver that cannot run this code (the
        browser viewer): ``amplitudes_many`` and ``fap_values_many`` computed from these, in this
        order, give the same values (see the module docstring)."""
        return {
            "expressions": list(self.model.expressions),
            "measures": list(self.measure_keys),
            "apex": self.apex.tolist(),  # (6, n_measures): p_a, rows in `expressions` order
            "neutral": self.neutral.tolist(),  # (n_measures,): p_n
            "f_max": np.asarray(self.f_max, float).tolist(),  # (6, n_measures), FAPU
            "min_span": MIN_SPAN,
            "rounding": _ROUNDING,
            "fap_numbers": list(self.fap_numbers),
            # value of FAP fap_numbers[i] = sum over measures j of amplitude_j * combine[j][i]
            "combine": self._combine.tolist(),
        }


def _check(p, ndim: int) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != ndim or p.shape[-1] != 6 or not np.all(np.isfinite(p)):
        shape = "(6,)" if ndim == 1 else "(n, 6)"
        raise ValueError(f"P(Theta) must be a finite {shape} array of the six expression probabilities")
    return p


def table_vi(model: ExpressionModel, expression: str) -> list[tuple[str, float, float, float]]:
    """Rows (FAP key, p_n, p_a, f_max) of Table VI for one expression: the FAPs whose
    intensity rises at that expression's apex (p_a > p_n), in `measure_keys` order."""
    s = FapSynthesizer(model)
    t = model.expressions.index(expression)
    return [(k, float(s.neutral[j]), float(s.apex[t, j]), float(s.f_max[t, j]))
            for j, k in enumerate(s.measure_keys) if s.span[t, j] >= MIN_SPAN]
