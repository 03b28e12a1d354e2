"""The analysis end's DBN filter (Eqs. 6-7): FAP quantities per frame -> P(Theta_t | e_1..t).

The DBN links only the Theta nodes of consecutive slices (Fig. 9, a first-order HMM on
Theta), so each step is: prior = transition applied to the last posterior; likelihood
P(e_t | Theta_t) = the static BN's exact likelihood with the hidden AU layer summed out
(`protocol.model.compiled`); posterior proportional to likelihood ** w x prior, where w is
the model's evidence weight (`ExpressionModel.evidence_weight`, 1 = the plain BN posterior; a
tempered likelihood, because the conditionally independent FAP nodes double-count correlated
measurements - see `lab.model.learn` for how w is chosen).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from protocol.model.model import ExpressionModel

Values = Mapping[str, "float | None"]


class ExpressionFilter:
    """Stateful filter over a stream of frames. Not thread-safe: one per stream."""

    def __init__(self, model: ExpressionModel, initial: np.ndarray | None = None):
        self.model = model
        self._compiled = model.compiled
        self._transition = model.transition_matrix()
        self._weight = model.evidence_weight
        n = len(model.expressions)
        self._initial = np.full(n, 1.0 / n) if initial is None else _distribution(initial, n)
        self._posterior = self._initial.copy()

    @property
    def posterior(self) -> np.ndarray:
        return self._posterior.copy()

    def reset(self) -> None:
        """Forget the past: back to the initial (neutral) distribution."""
        self._posterior = self._initial.copy()

    def update(self, values: Values | None) -> np.ndarray:
        """One frame. ``values``: FAPU quantities by MEASURES key; absent/None keys are
        unobserved (never imputed as low). ``None`` = no face: prediction only, which
        relaxes toward uniform (neutral). Returns P(Theta_t | e_1..t), (6,)."""
        levels = None if values is None else self.model.discretize(values)
        return self.update_levels(levels)

    def update_levels(self, levels: np.ndarray | None) -> np.ndarray:
        """As `update`, with already discretized levels ((n_fap,) ints, -1 unobserved)."""
        prior = self._posterior @ self._transition
        if levels is None:
            self._posterior = prior
        else:
            self._posterior = _bayes(self._tempered(self._compiled.likelihood(levels)), prior)
        return self._posterior.copy()

    def classify(self, values: Values) -> np.ndarray:
        """A still: one step from the initial prior, without touching the filter's state."""
        prior = self._initial @ self._transition
        return _bayes(self._tempered(self._compiled.likelihood(self.model.discretize(values))), prior)

    def _tempered(self, likelihood: np.ndarray) -> np.ndarray:
        if self._weight == 1.0:
            return likelihood
        # Scale first: the tempered ratios are what matter, and tiny likelihoods stay representable.
        top = likelihood.max()
        return (likelihood / top) ** self._weight if top > 0 else likelihood

    def run(self, values: np.ndarray) -> np.ndarray:
        """Filter a whole sequence: ``values`` (n, n_fap) FAPU in `measure_keys` order, NaN =
        unobserved (an all-NaN row = no face). Returns (n, 6). Starts from the current state."""
        out = np.empty((len(values), len(self.model.expressions)))
        for i, lv in enumerate(self.model.discretize_array(values)):
            out[i] = self.update_levels(lv)
        return out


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
