"""Neutral calibration: make a neutral face equally likely under all six expressions.

The paper defines neutral as the uniform distribution over the six expressions. A face with
every measured FAP low must therefore have the same likelihood under each Theta state, or
the DBN, fed neutral frames for a while, drifts toward the expression with the fewest AUs
(each neutral frame multiplies the same small bias in). We enforce it through the onset
probabilities P(expression node = yes | Theta = its expression) = o_t:

    P(neutral | t) = (1 - o_t) L0 + o_t A_t,

with L0 = P(neutral | nothing acting) (the same for all t) and A_t = P(neutral | expression t
shown). Keeping the largest P(neutral | t) =: V and solving o_t = (L0 - V) / (L0 - A_t) only
lowers onsets, never raises them. Applied to the expert prior and after every EM fit.
"""

from __future__ import annotations

import numpy as np

from protocol.facs import MEASURES
from protocol.model.structure import MEASURE_KEYS, NODES
from protocol.vocabulary import EXPRESSION_ABBREVIATIONS, EXPRESSIONS


def neutral_levels() -> np.ndarray:
    """Every measured FAP low; the unmeasured cheeks (41/42) unobserved."""
    return np.array([0 if MEASURES[k].measured else -1 for k in MEASURE_KEYS])


def calibrate_neutral(model):
    c = model.compiled
    per_branch = c.branch_likelihood(neutral_levels()[None])[0] * c.branch_probability  # pi_b P(neutral | b)
    onset, off_lik, on_lik = np.zeros(6), np.zeros(6), np.zeros(6)
    for t, e in enumerate(EXPRESSIONS):
        onset[t] = model.cpts[EXPRESSION_ABBREVIATIONS[e]][t, 1]
        seg = c.branch_theta == t
        off = seg & np.array([b.groups is None for b in c.branches])
        off_lik[t] = per_branch[off].sum() / (1 - onset[t])  # L0
        on_lik[t] = per_branch[seg & ~off].sum() / onset[t]  # A_t
    if not (np.all(onset > 0) and np.all(onset < 1)):
        return model
    L0 = off_lik.mean()
    V = ((1 - onset) * L0 + onset * on_lik).max()
    cpts = {n: np.array(t) for n, t in model.cpts.items()}
    for t, e in enumerate(EXPRESSIONS):
        if L0 - on_lik[t] > 0:
            o = float(np.clip((L0 - V) / (L0 - on_lik[t]), 1e-6, onset[t]))
            cpts[EXPRESSION_ABBREVIATIONS[e]][t] = [1 - o, o]
    assert set(cpts) == set(NODES)
    return model.replace(cpts=cpts)
