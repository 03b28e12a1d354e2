"""`OwnFapEstimate`: a still's FAPs as if measured against the person's own calm face, estimated
from the FAPs measured against the generic face and the landmarker's blendshape scores.

Why: without a calm photo of the person every FAP is measured against the population-average
face and carries the person's resting offset (a wide mouth, low brows).  The landmarker's
blendshape scores (MediaPipe's 52, ARKit-named) are a network's reading of the expression
learned on many faces: they describe the motion, not the resting shape.  A linear map from
both to the FAPs the same photo gives against the person's calm photo (ridge regression,
learned by `lab.model.build` on photos that have one) lets the model's own FAP nodes, which
know what motions look like, read the still too (`ExpressionModel.likelihood_many`).

The map: ``own = bias + ((x - mean) / scale) @ weights``, x = the generic FAPs in
`protocol.model.structure.MEASURE_KEYS` order (an unobserved FAP counts as its mean) followed
by the named blendshape scores.  A FAP unobserved in the still stays unobserved in the
estimate.  The estimate is read as soft evidence (`level_weights`): each FAP's levels weighted by a
Gaussian of the map's error (``error_sd``, its residual spread on the photos it was learned on)
around the estimate, not as one hard level.  Why: the estimate misses by tens of FAPU, and read as
a hard level a calm face's estimate reads as a motion as often as not.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from protocol.model.special import normal_cdf

from protocol.model.arrays import finite_array
from protocol.model.structure import MEASURE_KEYS


class OwnEstimateError(ValueError):
    """A malformed map (one-line message)."""


class OwnFapEstimate:
    """Immutable linear map (generic FAPs, blendshapes) -> own-neutral FAPs."""

    def __init__(self, blendshapes: Sequence[str], mean: np.ndarray, scale: np.ndarray,
                 weights: np.ndarray, bias: np.ndarray, error_sd: np.ndarray, doc: str = ""):
        self.blendshapes = tuple(blendshapes)
        n_in, n_out = len(MEASURE_KEYS) + len(self.blendshapes), len(MEASURE_KEYS)
        self.mean, self.scale = _array(mean, (n_in,), "mean"), _array(scale, (n_in,), "scale")
        self.weights, self.bias = _array(weights, (n_in, n_out), "weights"), _array(bias, (n_out,), "bias")
        self.error_sd = _array(error_sd, (n_out,), "error_sd")
        if np.any(self.scale <= 0) or np.any(self.error_sd <= 0):
            raise OwnEstimateError("own estimate: every scale and error_sd must be > 0")
        self.doc = doc

    def estimate(self, values: np.ndarray, blendshapes: np.ndarray) -> np.ndarray:
        """(n, n_fap) generic FAPs (NaN unobserved) and (n, len(self.blendshapes)) scores ->
        (n, n_fap) estimated own-neutral FAPs, NaN where the still's FAP was unobserved."""
        values = np.atleast_2d(np.asarray(values, dtype=np.float64))
        shapes = np.atleast_2d(np.asarray(blendshapes, dtype=np.float64))
        x = np.hstack([values, shapes])
        x = np.where(np.isnan(x), self.mean, x)
        own = self.bias + ((x - self.mean) / self.scale) @ self.weights
        return np.where(np.isnan(values), np.nan, own)

    def level_weights(self, values: np.ndarray, blendshapes: np.ndarray, cut_points: np.ndarray) -> np.ndarray:
        """(n, n_fap, 3) soft evidence on the own FAP nodes: P(low / middle / high) of each FAP under
        N(estimate, error_sd) with the own cut points ((n_fap, 2) FAPU); an unobserved FAP (1, 1, 1)."""
        own = self.estimate(values, blendshapes)
        z = (np.asarray(cut_points, dtype=np.float64)[None] - own[..., None]) / self.error_sd[None, :, None]
        below = normal_cdf(z)  # (n, n_fap, 2): P(FAP < each cut point)
        q = np.stack([below[..., 0], below[..., 1] - below[..., 0], 1.0 - below[..., 1]], axis=-1)
        return np.where(np.isnan(own)[..., None], 1.0, q)

    def scores(self, named: Mapping[str, float]) -> np.ndarray:
        """(k,) this map's blendshape inputs from {name: score} (a missing one counts as its mean)."""
        n = len(MEASURE_KEYS)
        return np.array([float(named.get(b, self.mean[n + i])) for i, b in enumerate(self.blendshapes)])

    def json_object(self) -> dict:
        return {"blendshapes": list(self.blendshapes), "mean": self.mean.tolist(), "scale": self.scale.tolist(),
                "weights": self.weights.tolist(), "bias": self.bias.tolist(), "error_sd": self.error_sd.tolist(),
                "doc": self.doc}

    @classmethod
    def from_json(cls, obj: Mapping) -> OwnFapEstimate:
        try:
            return cls(obj["blendshapes"], np.array(obj["mean"]), np.array(obj["scale"]),
                       np.array(obj["weights"]), np.array(obj["bias"]), np.array(obj["error_sd"]),
                       str(obj.get("doc", "")))
        except (KeyError, TypeError, ValueError) as exc:
            raise OwnEstimateError(f"own estimate: malformed ({exc})") from None


def _array(a, shape: tuple[int, ...], name: str) -> np.ndarray:
    return finite_array(a, shape, f"own estimate: {name}", OwnEstimateError)
