"""Exact ancestral sampling from the model (synthetic data for tests and the learner)."""

from __future__ import annotations

import numpy as np

from protocol.model.model import ExpressionModel
from protocol.model.structure import FAP_NODES, NODES, THETA


def sample_levels(model: ExpressionModel, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """FAP levels (n, n_fap) drawn from the BN given each row's Theta index (n,): every node
    in topological order from its CPT row (first parent most significant)."""
    theta = np.asarray(theta)
    state = {THETA: theta}
    for name, node in NODES.items():
        if name == THETA:
            continue
        row = np.zeros(len(theta), dtype=np.int64)
        for p in node.parents:
            row = row * len(NODES[p].states) + state[p]
        cdf = np.cumsum(model.cpts[name][row], axis=1)
        state[name] = (rng.random((len(theta), 1)) > cdf[:, :-1]).sum(axis=1)
    return np.stack([state[f] for f in FAP_NODES], axis=1).astype(np.int8)


def levels_to_values(model: ExpressionModel, levels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """FAPU values inside each level's interval (low below the first cut, high above the second)."""
    t1, t2 = model.thresholds[:, 0], model.thresholds[:, 1]
    u = rng.random(levels.shape)
    low = t1 - (0.2 + u) * t1
    mid = t1 + u * (t2 - t1)
    high = t2 + u * (t2 - t1)
    return np.where(levels == 0, low, np.where(levels == 1, mid, high)).astype(np.float64)
