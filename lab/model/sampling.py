"""Exact ancestral sampling from the model (synthetic data for tests and the learner)."""

from __future__ import annotations

import numpy as np

from protocol.model.model import ExpressionModel


def sample_levels(model: ExpressionModel, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """FAP levels (n, n_fap) drawn from the BN given each row's Theta index (n,)."""
    c = model.compiled
    theta = np.asarray(theta)
    configs = np.empty(len(theta), dtype=np.int64)
    for t in np.unique(theta):
        idx = np.flatnonzero(theta == t)
        seg = np.flatnonzero(c.theta_of == t)
        w = c.weights[seg] / c.weights[seg].sum()
        configs[idx] = rng.choice(seg, size=len(idx), p=w)
    probs = c.table[:, :3, :][:, :, configs]  # (n_fap, 3, n)
    cdf = np.cumsum(probs, axis=1)
    u = rng.random((probs.shape[0], 1, len(theta)))
    return (u > cdf[:, :2, :]).sum(axis=1).T.astype(np.int8)


def levels_to_values(model: ExpressionModel, levels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """FAPU values inside each level's interval (low below the first cut, high above the second)."""
    t1, t2 = model.thresholds[:, 0], model.thresholds[:, 1]
    u = rng.random(levels.shape)
    low = t1 - (0.2 + u) * t1
    mid = t1 + u * (t2 - t1)
    high = t2 + u * (t2 - t1)
    return np.where(levels == 0, low, np.where(levels == 1, mid, high)).astype(np.float64)
