"""`DirectReading`: a still's second reading, a multinomial logistic regression from its measured FAPs straight to Theta.

Why: the BN reads a still through its hidden AU layer and 3-level FAP nodes; a regression on the
same measured numbers keeps what the levels round away (how far a brow moved, not only whether),
and the two err on different photos.  A still measured against the person's calm photo is read by
both, P(Theta | e) proportional to L_BN(Theta) ** a * (P_direct(Theta) / P_direct(Theta | no FAP)) ** b
(a = the model's still weight, b = ``exponent``; the ratio makes the reading evidence, `log_evidence`), both fitted on held-out people by the build (`lab.model.direct_reading`),
which measured the product against each reading alone within and across the photo sets
(lab/model/README.md).  The BN stays the model: it alone gives the likelihood a video frame is
filtered with and the structure the synthesizer rebuilds every FAP from; this reading only sharpens
a still's answer.  Video frames are not read so (their weights were fitted without it).

A still measured against the generic face (no calm photo of the person) has a reading of its own,
on its FAPs and the landmarker's blendshape scores (``blendshapes``), with a seventh class: calm.
Why: against the person's calm photo a calm face measures all zeros, which the reading above reads
as nothing observed (neutral); against the generic face a calm face measures its resting offsets,
which look like some expression to any reading of six.  So the generic reading also says how
likely the still is calm (`calm_probability`), and the still reads P = c * uniform + (1 - c) *
P(Theta | an expression is shown): calm is uniform Theta on the wire
(`protocol.model.model.ExpressionModel.still_likelihood_many`).

The map: ``P_direct = softmax(((x - mean) / scale) @ weights[:-1] + weights[-1])``, x = the still's
FAPs of `keys` (FAPU against the calm photo or the generic face), then its measures of `extras`
(`protocol.facs.EXTRA_MEASURES`: the inner lip and more, which the BN has no node for), then the
`blendshapes` scores; an unobserved FAP, measure or score counts as its mean, i.e. adds nothing
(missing FAPs stay unobserved).  ``weights`` has 6 columns (the expressions) or 7 (the expressions,
then calm).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from protocol.model.special import log_softmax

from protocol.facs import EXTRA_KEYS
from protocol.model.arrays import finite_array, keyed_vector
from protocol.model.structure import MEASURE_KEYS


class DirectReadingError(ValueError):
    """A malformed reading (one-line message)."""


class DirectReading:
    """Immutable linear-softmax map from a still's FAPs (and blendshape scores) to P(Theta) (and calm)."""

    def __init__(self, keys: Sequence[str], mean: np.ndarray, scale: np.ndarray, weights: np.ndarray,
                 exponent: float, doc: str = "", blendshapes: Sequence[str] = (), extras: Sequence[str] = ()):
        self.keys, self.blendshapes, self.extras = tuple(keys), tuple(blendshapes), tuple(extras)
        unknown = set(self.keys) - set(MEASURE_KEYS)
        if unknown or not self.keys:
            raise DirectReadingError(f"direct reading: keys must be FAP measures, got {sorted(unknown) or 'none'}")
        if set(self.extras) - set(EXTRA_KEYS):
            raise DirectReadingError(f"direct reading: unknown extra measures {sorted(set(self.extras) - set(EXTRA_KEYS))}")
        self._columns = np.array([MEASURE_KEYS.index(k) for k in self.keys])
        self._extra_columns = np.array([EXTRA_KEYS.index(k) for k in self.extras], dtype=np.intp)
        n = len(self.keys) + len(self.extras) + len(self.blendshapes)
        self.mean, self.scale = _array(mean, (n,), "mean"), _array(scale, (n,), "scale")
        classes = np.shape(weights)[1] if np.ndim(weights) == 2 else 0
        if classes not in (6, 7):
            raise DirectReadingError("direct reading: weights need 6 columns (the expressions) or 7 (and calm)")
        self.weights = _array(weights, (n + 1, classes), "weights")
        self.reads_calm = classes == 7
        if np.any(self.scale <= 0):
            raise DirectReadingError("direct reading: every scale must be > 0")
        if not (np.isfinite(exponent) and exponent >= 0):
            raise DirectReadingError("direct reading: the exponent must be finite and >= 0")
        self.exponent = float(exponent)
        self.doc = doc
        self._log_nothing_observed = self.log_posteriors(np.full((1, len(MEASURE_KEYS)), np.nan))[0]

    def log_posteriors(self, values: np.ndarray, blendshapes: np.ndarray | None = None,
                       extras: np.ndarray | None = None) -> np.ndarray:
        """(n, n_fap) FAPU in `MEASURE_KEYS` order (NaN unobserved), (n, len(self.blendshapes)) scores
        and (n, len(EXTRA_KEYS)) extra measures in `EXTRA_KEYS` order (None or NaN: not given) ->
        (n, 6 or 7) log P_direct of the classes."""
        x = np.atleast_2d(np.asarray(values, dtype=np.float64))
        parts = [x[:, self._columns]]
        if self.extras:
            parts.append(_given(extras, len(x), len(EXTRA_KEYS))[:, self._extra_columns])
        if self.blendshapes:
            parts.append(_given(blendshapes, len(x), len(self.blendshapes)))
        x = np.hstack(parts)
        z = np.where(np.isnan(x), 0.0, (x - self.mean) / self.scale)
        return log_softmax(z @ self.weights[:-1] + self.weights[-1], axis=1)

    def log_evidence(self, values: np.ndarray, blendshapes: np.ndarray | None = None,
                     extras: np.ndarray | None = None) -> np.ndarray:
        """(n, 6) what the reading says of Theta beyond what it says of a still with nothing observed:
        log P_direct(Theta | x) - log P_direct(Theta | no FAP), up to a constant per row.  Why: the
        regression's intercept carries its training photos' class balance, and a FAP the still does
        not show must leave the posterior as it was (a still with none observed reads neutral)."""
        return self.read(values, blendshapes, extras)[0]

    def calm_probability(self, values: np.ndarray, blendshapes: np.ndarray | None = None,
                         extras: np.ndarray | None = None) -> np.ndarray:
        """(n,) P(the still shows a calm face), for a reading with a calm class (`reads_calm`)."""
        if not self.reads_calm:
            raise DirectReadingError("direct reading: this reading has no calm class")
        return self.read(values, blendshapes, extras)[1]

    def read(self, values: np.ndarray, blendshapes: np.ndarray | None = None,
             extras: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """(`log_evidence`, `calm_probability` or None for a reading without a calm class), in one pass."""
        lp = self.log_posteriors(values, blendshapes, extras)
        return (lp - self._log_nothing_observed)[:, :6], (np.exp(lp[:, 6]) if self.reads_calm else None)

    def replace(self, exponent: float) -> DirectReading:
        return DirectReading(self.keys, self.mean, self.scale, self.weights, exponent, self.doc, self.blendshapes,
                             self.extras)

    def json_object(self) -> dict:
        shapes = {"blendshapes": list(self.blendshapes)} if self.blendshapes else {}
        extras = {"extras": list(self.extras)} if self.extras else {}
        return {"keys": list(self.keys)} | extras | shapes | {
            "mean": self.mean.tolist(), "scale": self.scale.tolist(), "weights": self.weights.tolist(),
            "exponent": self.exponent, "doc": self.doc}

    @classmethod
    def from_json(cls, obj: Mapping) -> DirectReading:
        try:
            return cls(obj["keys"], np.array(obj["mean"]), np.array(obj["scale"]), np.array(obj["weights"]),
                       float(obj["exponent"]), str(obj.get("doc", "")), tuple(obj.get("blendshapes", ())),
                       tuple(obj.get("extras", ())))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, DirectReadingError):
                raise
            raise DirectReadingError(f"direct reading: malformed ({exc})") from None


def extras_vector(values: Mapping[str, float | None] | None) -> np.ndarray:
    """(len(EXTRA_KEYS),) a still's extra measures keyed by `EXTRA_KEYS` -> floats, NaN = not measured
    (as `ExpressionModel.values_vector` reads its FAPs)."""
    return keyed_vector(values or {}, EXTRA_KEYS, "extra measure", "protocol.facs.EXTRA_MEASURES")


def mixed_with_uniform(p: np.ndarray, calm: np.ndarray) -> np.ndarray:
    """(n, k) rows P = calm * uniform + (1 - calm) * p: a still read calm with probability `calm` (n,)
    reads uniform Theta, neutral on the wire (`ExpressionModel.still_likelihood_many`)."""
    return (1.0 - calm)[:, None] * p + calm[:, None] / p.shape[1]


def _given(a: np.ndarray | None, n: int, k: int) -> np.ndarray:
    return np.full((n, k), np.nan) if a is None else np.atleast_2d(np.asarray(a, dtype=np.float64))


def _array(a, shape: tuple[int, ...], name: str) -> np.ndarray:
    return finite_array(a, shape, f"direct reading: {name}", DirectReadingError)
