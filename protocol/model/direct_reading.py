"""`DirectReading`: a still's second reading, a multinomial logistic regression from its measured FAPs straight to Theta.

Why: the BN reads a still through its hidden AU layer and 3-level FAP nodes; a regression on the
same measured numbers keeps what the levels round away (how far a brow moved, not only whether),
and the two err on different photos.  A still measured against the person's calm photo is read by
both, P(Theta | e) proportional to L_BN(Theta) ** a * (P_direct(Theta) / P_direct(Theta | no FAP)) ** b
(a = the model's still weight, b = ``exponent``; the ratio makes the reading evidence, `log_evidence`), both fitted on held-out people by the build (`lab.model.direct_reading`),
which measured the product against each reading alone within and across the photo sets
(lab/model/README.md).  The BN stays the model: it alone gives the likelihood a video frame is
filtered with and the structure the synthesizer rebuilds every FAP from; this reading only sharpens
a still's answer.  Video frames and generic-measured stills are not read so (their weights were
fitted without it).

The map: ``P_direct = softmax(((x - mean) / scale) @ weights[:-1] + weights[-1])``, x = the still's
FAPs of `keys` (FAPU against the calm photo); an unobserved FAP counts as its mean, i.e. adds
nothing (missing FAPs stay unobserved).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from protocol.model.arrays import finite_array
from protocol.model.structure import MEASURE_KEYS


class DirectReadingError(ValueError):
    """A malformed reading (one-line message)."""


class DirectReading:
    """Immutable linear-softmax map from a still's FAPs to P(Theta)."""

    def __init__(self, keys: Sequence[str], mean: np.ndarray, scale: np.ndarray, weights: np.ndarray,
                 exponent: float, doc: str = ""):
        self.keys = tuple(keys)
        unknown = set(self.keys) - set(MEASURE_KEYS)
        if unknown or not self.keys:
            raise DirectReadingError(f"direct reading: keys must be FAP measures, got {sorted(unknown) or 'none'}")
        self._columns = np.array([MEASURE_KEYS.index(k) for k in self.keys])
        n = len(self.keys)
        self.mean, self.scale = _array(mean, (n,), "mean"), _array(scale, (n,), "scale")
        self.weights = _array(weights, (n + 1, 6), "weights")
        if np.any(self.scale <= 0):
            raise DirectReadingError("direct reading: every scale must be > 0")
        if not (np.isfinite(exponent) and exponent >= 0):
            raise DirectReadingError("direct reading: the exponent must be finite and >= 0")
        self.exponent = float(exponent)
        self.doc = doc
        self._log_nothing_observed = self.log_posteriors(np.full((1, len(MEASURE_KEYS)), np.nan))[0]

    def log_posteriors(self, values: np.ndarray) -> np.ndarray:
        """(n, n_fap) FAPU in `MEASURE_KEYS` order (NaN unobserved) -> (n, 6) log P_direct(Theta)."""
        x = np.atleast_2d(np.asarray(values, dtype=np.float64))[:, self._columns]
        z = np.where(np.isnan(x), 0.0, (x - self.mean) / self.scale)
        s = z @ self.weights[:-1] + self.weights[-1]
        s -= s.max(axis=1, keepdims=True)
        return s - np.log(np.exp(s).sum(axis=1, keepdims=True))

    def log_evidence(self, values: np.ndarray) -> np.ndarray:
        """(n, 6) what the reading says of Theta beyond what it says of a still with nothing observed:
        log P_direct(Theta | x) - log P_direct(Theta | no FAP), up to a constant per row.  Why: the
        regression's intercept carries its training photos' class balance, and a FAP the still does
        not show must leave the posterior as it was (a still with none observed reads neutral)."""
        return self.log_posteriors(values) - self._log_nothing_observed

    def replace(self, exponent: float) -> DirectReading:
        return DirectReading(self.keys, self.mean, self.scale, self.weights, exponent, self.doc)

    def json_object(self) -> dict:
        return {"keys": list(self.keys), "mean": self.mean.tolist(), "scale": self.scale.tolist(),
                "weights": self.weights.tolist(), "exponent": self.exponent, "doc": self.doc}

    @classmethod
    def from_json(cls, obj: Mapping) -> DirectReading:
        try:
            return cls(obj["keys"], np.array(obj["mean"]), np.array(obj["scale"]), np.array(obj["weights"]),
                       float(obj["exponent"]), str(obj.get("doc", "")))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, DirectReadingError):
                raise
            raise DirectReadingError(f"direct reading: malformed ({exc})") from None


def _array(a, shape: tuple[int, ...], name: str) -> np.ndarray:
    return finite_array(a, shape, f"direct reading: {name}", DirectReadingError)
