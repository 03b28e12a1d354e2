"""The synthesis end (Eqs. 8-11): the received P(Theta) -> FAP intensities -> FAP amplitudes.

Given only P(Theta | e), each FAP's distribution is P(X_j | e) = sum_theta P(X_j | theta)
P(theta | e) (Eq. 10 with Theta' = Theta, the channel being lossless): a fixed linear map of
the six probabilities, precompiled once per model.

"True" of a 3-level FAP node: we use the expected level on a 0..1 scale,
P(X_j = true | e) := (P(middle) + 2 P(high)) / 2 = E[level] / 2. The paper's synthesis nodes
are binary; with our shared 3-level nodes, "level != low" would make a jaw drop (AU26,
middle) and a mouth stretch (AU27, high) equally "true". The expected level keeps that
difference, is still linear in P(Theta), and lies in [0, 1] like a probability.

Eq. 11, f = (p_c - p_n) / (p_a - p_n) * f_max, with one ratio per FAP measure:

    amplitude_j = gain_j * (p_c,j - p_n,j),   p_n = P(X_j = true | uniform Theta = neutral)

and the signed MPEG-4 FAP = amplitude(k) - amplitude(k_) (a unidirectional FAP - the jaw,
the cheeks - is clipped at 0).  Why not the ratio of the *dominant* expression, as the paper
reads: the analysis end sends graded probabilities (`protocol.model.transition`), often with
no clear winner, and switching f_max / (p_a - p_n) with the arg max made the rebuilt FAP
jump whenever the arg max flipped between two near-equal expressions (and needed a guard
against dividing by a near-zero span).  One ratio per FAP keeps the amplitude a continuous,
monotone, linear function of P(Theta): zero exactly at neutral, growing with the rise of the
FAP's intensity the BN predicts, and a FAP may fall below neutral (brows lowered while
P(anger) rises) instead of being clipped to 0.

The gains: learned by least squares on (received P(Theta), measured FAP) pairs
(`lab.model.dynamics.fit_synthesis_gains`, stored in the model JSON); a model without them
uses the paper's calibration, gain = f_max / (p_a - p_n) of the expression whose apex moves
the FAP most, so that expression's apex gives exactly its f_max (Table VI).
"""

from __future__ import annotations

import numpy as np

from protocol.facs import MEASURES, USED_FAPS
from protocol.model.model import ExpressionModel
from protocol.vocabulary import FAPS

_INTENSITY = np.array([0.0, 0.5, 1.0])  # E[level] / 2
MIN_SPAN = 0.02  # p_a - p_n below this: the expression does not move the FAP (Table VI lists it not)
_ROUNDING = 1e-9  # FAPU: |amplitude| below this is float rounding of "neutral"


def default_gains(apex: np.ndarray, neutral: np.ndarray, f_max: np.ndarray) -> np.ndarray:
    """(n_fap,) f_max / (p_a - p_n) of the expression with the largest span, 0 where no
    expression moves the FAP by MIN_SPAN (Eq. 11's calibration without learned gains)."""
    span = apex - neutral
    top = span.argmax(axis=0)
    cols = np.arange(span.shape[1])
    best = span[top, cols]
    return np.where(best >= MIN_SPAN, f_max[top, cols] / np.where(best >= MIN_SPAN, best, 1.0), 0.0)


class FapSynthesizer:
    def __init__(self, model: ExpressionModel):
        self.model = model
        self.measure_keys = model.measure_keys
        # (6, n_fap): P(X_j = true | Theta = theta), the apex intensities p_a per expression.
        self.apex = model.compiled.fap_given_theta @ _INTENSITY
        self.neutral = self.apex.mean(axis=0)  # p_n: uniform Theta
        self.f_max = model.f_max  # (6, n_fap)
        self.span = self.apex - self.neutral
        self.gain = (model.synthesis_gain if model.synthesis_gain is not None
                     else default_gains(self.apex, self.neutral, self.f_max))
        # Signed MPEG-4 FAPs: value = amp(k) - amp(k_) where an opposite variant exists.
        self.fap_numbers = USED_FAPS
        self._combine = np.zeros((len(self.measure_keys), len(self.fap_numbers)))
        for j, k in enumerate(self.measure_keys):
            m = MEASURES[k]
            self._combine[j, self.fap_numbers.index(m.fap)] = -1.0 if m.opposite else 1.0
        self._one_way = np.array([FAPS[n].bidirectional is False for n in self.fap_numbers])
        # Linear in P(Theta): amplitudes = P @ _amp (sum_theta P(theta) = 1 removes p_n).
        self._amp = self.span * self.gain  # (6, n_fap)

    # ---- one frame --------------------------------------------------------------------
    def probabilities(self, p_theta) -> np.ndarray:
        """P(X_j = true | e) for every FAP node, (n_fap,) in `measure_keys` order."""
        return _check(p_theta, 1) @ self.apex

    def amplitudes(self, p_theta) -> dict[str, float]:
        """Eq. 11 amplitude (FAPU; negative: below neutral) of every FAP measure, by MEASURES key."""
        return dict(zip(self.measure_keys, self.amplitudes_many(_check(p_theta, 1)[None])[0].tolist()))

    def fap_values(self, p_theta) -> dict[int, float]:
        """Signed MPEG-4 FAP values in FAPU by FAP number (e.g. 31 = amp(31) - amp(31_))."""
        return dict(zip(self.fap_numbers, self.fap_values_many(_check(p_theta, 1)[None])[0].tolist()))

    # ---- many frames (n, 6) -----------------------------------------------------------
    def probabilities_many(self, p_theta) -> np.ndarray:
        return _check(p_theta, 2) @ self.apex

    def amplitudes_many(self, p_theta) -> np.ndarray:
        """(n, n_fap) amplitudes in FAPU."""
        return _snap(_check(p_theta, 2) @ self._amp)

    def fap_values_many(self, p_theta) -> np.ndarray:
        """(n, n_faps) signed FAP values, columns in `fap_numbers` order."""
        values = self.amplitudes_many(p_theta) @ self._combine
        values[:, self._one_way] = np.maximum(values[:, self._one_way], 0.0)
        return values

    # ---- for receivers in other languages --------------------------------------------
    def describe(self) -> dict:
        """This map as plain numbers (JSON-able), for a receiver that cannot run this code (the
        browser viewer): for six probabilities p, amplitude_j = sum_t p[t] * amplitude[t][j]
        (|x| < rounding -> 0), value of FAP fap_numbers[i] = sum_j amplitude_j * combine[j][i],
        then max(value, 0) where one_way[i] - exactly `amplitudes_many` and `fap_values_many`."""
        return {
            "expressions": list(self.model.expressions),
            "measures": list(self.measure_keys),
            "apex": self.apex.tolist(),  # (6, n_measures): p_a, rows in `expressions` order
            "neutral": self.neutral.tolist(),  # (n_measures,): p_n
            "gain": np.asarray(self.gain, float).tolist(),  # (n_measures,) FAPU per unit of p_c - p_n
            "amplitude": self._amp.tolist(),  # (6, n_measures) = (apex - neutral) * gain
            "rounding": _ROUNDING,
            "fap_numbers": list(self.fap_numbers),
            "combine": self._combine.tolist(),
            "one_way": self._one_way.tolist(),  # unidirectional FAPs (jaw, cheeks): clipped at 0
        }


def _snap(x: np.ndarray) -> np.ndarray:
    return np.where(np.abs(x) < _ROUNDING, 0.0, x)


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
