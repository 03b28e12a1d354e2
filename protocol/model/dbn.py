"""The analysis end's DBN filter (Eqs. 6-7): FAP quantities per frame -> P(Theta_t | e_1..t).

The DBN links only the Theta nodes of consecutive slices (Fig. 9, a first-order HMM on
Theta), so each step is: prior = the transition (`protocol.model.transition`) over the time
since the last frame applied to the last posterior; likelihood P(e_t | Theta_t) = the static
BN's exact likelihood with the hidden AU layer summed out (`protocol.model.compiled`);
posterior proportional to likelihood ** w x prior.

Two weights w, both in the model file: a video frame uses the transition's
``evidence_weight`` (consecutive frames measure the same face again, so each counts for
little; learned from the CK+ sequences, `lab.model.dynamics`), a still (`classify`) the
model's ``evidence_weight`` (a tempered likelihood, because the conditionally independent
FAP nodes double-count correlated measurements - see `lab.model.evaluate`), and a still its
direct reading too, the one of what it was measured against (`ExpressionModel.still_likelihood_many`,
`protocol.model.direct_reading`; video frames are read by the BN alone).  Where the
transition has none, a video frame uses the still weight.

Time: `update` takes the frame's timestamp (seconds); the transition decays by the real
interval since the previous frame, so the filter behaves the same at 25 and 30 fps and
across a dropped frame.  Without timestamps every step is one frame at the model's fps.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from protocol.model.direct_reading import extras_vector
from protocol.model.model import ExpressionModel
from protocol.model.transition import Transition

Values = Mapping[str, "float | None"]
# Intervals longer than this many nominal frames are treated as a gap of that length: a
# paused stream or a clock jump should relax toward neutral, not break the arithmetic.
_MAX_GAP_FRAMES = 300.0


class ExpressionFilter:
    """Stateful filter over a stream of frames. Not thread-safe: one per stream.

    ``transition``: the temporal link to use instead of the model's (for learning it)."""

    def __init__(self, model: ExpressionModel, initial: np.ndarray | None = None,
                 transition: Transition | None = None):
        self.model = model
        self._compiled = model.compiled
        self._transition = transition = transition or model.transition
        self._nominal_dt = 1.0 / transition.fps
        w = transition.evidence_weight
        self._frame_weight = model.evidence_weight if w is None else w
        n = len(model.expressions)
        self._uniform = np.full(n, 1.0 / n)
        self._initial = self._uniform.copy() if initial is None else _distribution(initial, n)
        self._posterior = self._initial.copy()
        self._last_time: float | None = None
        self._stay_cache: tuple[float, float] = (self._nominal_dt, transition.stay_over(self._nominal_dt))

    @property
    def posterior(self) -> np.ndarray:
        return self._posterior.copy()

    def reset(self) -> None:
        """Forget the past: back to the initial (neutral) distribution."""
        self._posterior = self._initial.copy()
        self._last_time = None

    def update(self, values: Values | None, timestamp_s: float | None = None, evidence: str = "own",
               blendshapes: np.ndarray | None = None) -> np.ndarray:
        """One frame. ``values``: FAPU quantities by MEASURES key; absent/None keys are
        unobserved (never imputed as low). ``None`` = no face: prediction only, which
        relaxes toward uniform (neutral). ``timestamp_s``: the frame's time, for the interval
        since the previous frame (None: one nominal frame). ``evidence``: what the values were
        measured against, the person's own calm face ("own") or the generic face ("generic",
        `protocol.model.structure`). ``blendshapes``: a generic frame's scores in the order the
        model's `own_estimate` reads them (`ExpressionModel.likelihood_many`). Returns
        P(Theta_t | e_1..t), (6,)."""
        if values is None:
            return self._step(None, timestamp_s)
        return self._step(self._likelihood(values, evidence, blendshapes), timestamp_s)

    def update_levels(self, levels: np.ndarray | None, timestamp_s: float | None = None,
                      evidence: str = "own") -> np.ndarray:
        """As `update`, with already discretized levels ((n_fap,) ints, -1 unobserved)."""
        return self._step(None if levels is None else self._compiled.likelihood(levels, evidence), timestamp_s)

    def _likelihood(self, values: Values, evidence: str, blendshapes: np.ndarray | None) -> np.ndarray:
        x = self.model.values_vector(values)[None]
        return self.model.likelihood_many(x, evidence, None if blendshapes is None else np.asarray(blendshapes)[None])[0]

    def _step(self, likelihood: np.ndarray | None, timestamp_s: float | None) -> np.ndarray:
        stay = self._stay(timestamp_s)
        prior = stay * self._posterior + (1.0 - stay) * self._uniform
        if likelihood is None:
            self._posterior = prior
        else:
            self._posterior = _bayes(_tempered(likelihood, self._frame_weight), prior)
        return self._posterior.copy()

    def classify(self, values: Values, evidence: str = "own", blendshapes: np.ndarray | None = None,
                 extras: Values | None = None) -> np.ndarray:
        """A still: one step from the initial prior, without touching the filter's state.  ``extras``:
        its measures of `protocol.facs.EXTRA_MEASURES` by key, which only the direct reading reads."""
        s = self._transition.stay_over(self._nominal_dt)
        prior = s * self._initial + (1.0 - s) * self._uniform
        x = self.model.values_vector(values)[None]
        shapes = None if blendshapes is None else np.asarray(blendshapes)[None]
        more = None if extras is None else extras_vector(extras)[None]
        return _bayes(self.model.still_likelihood_many(x, evidence, shapes, more)[0], prior)

    def _stay(self, timestamp_s: float | None) -> float:
        if timestamp_s is None or self._last_time is None:
            dt = self._nominal_dt
        else:
            dt = min(max(timestamp_s - self._last_time, 0.0), _MAX_GAP_FRAMES * self._nominal_dt)
        if timestamp_s is not None:
            self._last_time = timestamp_s
        if dt != self._stay_cache[0]:  # the interval is nearly always the same: pow once
            self._stay_cache = (dt, self._transition.stay_over(dt))
        return self._stay_cache[1]

    def run(self, values: np.ndarray, timestamps_s: np.ndarray | None = None, evidence: str = "own",
            blendshapes: np.ndarray | None = None) -> np.ndarray:
        """Filter a whole sequence: ``values`` (n, n_fap) FAPU in `measure_keys` order, NaN =
        unobserved (an all-NaN row = no face), measured against `evidence`; ``timestamps_s`` (n,)
        or None (nominal frames); ``blendshapes`` (n, k) as `update` takes them. Every frame's
        likelihood in one batch (`ExpressionModel.likelihood_many`), as `update` computes it.
        Returns (n, 6). Starts from the current state."""
        values = np.asarray(values, dtype=np.float64)
        out = np.empty((len(values), len(self.model.expressions)))
        likelihood = self.model.likelihood_many(values, evidence, blendshapes)
        no_face = np.all(np.isnan(values), axis=1)
        for i, lik in enumerate(likelihood):
            t = None if timestamps_s is None else float(timestamps_s[i])
            out[i] = self._step(None if no_face[i] else lik, t)
        return out


def _tempered(likelihood: np.ndarray, weight: float) -> np.ndarray:
    if weight == 1.0:
        return likelihood
    # Scale first: the tempered ratios are what matter, and tiny likelihoods stay representable.
    top = likelihood.max()
    return (likelihood / top) ** weight if top > 0 else likelihood


def _bayes(likelihood: np.ndarray, prior: np.ndarray) -> np.ndarray:
    joint = likelihood * prior
    total = joint.sum()
    return prior.copy() if not total > 0 else joint / total


def _distribution(p, n: int) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.shape != (n,) or np.any(~np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"a distribution over the {n} expressions must be {n} non-negative numbers")
    return p / p.sum()


def classify(model: ExpressionModel, values: Values) -> np.ndarray:
    """P(Theta | e) for a still photo, from the uniform prior."""
    return ExpressionFilter(model).classify(values)
