"""Conditional-likelihood (discriminative) refinement of the model's tables.

EM (`lab.model.learn.fit_cpts`) maximises P(e | Theta): it spends the tables on describing
every FAP's spread, which is not the same as telling the expressions apart.  This step starts
from the EM model and maximises

    sum_n sum_t q[n, t] log P(t | e_n)  +  alpha * log Dirichlet/Beta(tables | EM model),

q the row's label (one-hot, the observers' shares, or uniform for a calm photo: a calm face
should read as neutral), by L-BFGS over each table row's log-odds.  The gradient is exact and
cheap: for a table entry it is the expected count under the label minus the expected count
under the model's own posterior (`lab.model.counts`), minus the prior's pull.  The structure,
the structural zeros and the FACS ORs do not change, so the result is a model of the same
family (the exact filter and pyAgrum read it as before).

The build applies it to the generic FAP nodes alone (`lab.model.learn.learn_generic`,
``evidence="generic", hidden=False``); for the own nodes it was measured and not adopted
(lab/model/README.md: better within a set, worse across sets).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from lab.model.counts import CountMap, expected_counts
from lab.model.data import NEUTRAL, FapTable
from protocol.model.model import ExpressionModel
from protocol.model.structure import NODES, leaf_nodes
from protocol.vocabulary import EXPRESSIONS

ALPHA = 5.0  # prior pseudo-counts per row, centred on the EM tables
MAX_ITERATIONS = 100
_HIDDEN = tuple(n for n, node in NODES.items() if node.role in ("expression", "group", "au"))


def _row(name: str) -> int:
    node = NODES[name]
    return EXPRESSIONS.index(node.expression) if node.role == "expression" else 1


def _pack(model: ExpressionModel, faps: tuple[str, ...], hidden: tuple[str, ...]) -> np.ndarray:
    parts = [np.log(np.clip(model.cpts[f], 1e-12, None)).ravel() for f in faps]
    p = np.array([model.cpts[h][_row(h), 1] for h in hidden])
    p = np.clip(p, 1e-9, 1 - 1e-9)
    parts.append(np.log(p / (1 - p)))
    return np.concatenate(parts)


def _unpack(model: ExpressionModel, x: np.ndarray, faps: tuple[str, ...], hidden: tuple[str, ...]) -> ExpressionModel:
    cpts = {n: np.array(t) for n, t in model.cpts.items()}
    o = 0
    for f in faps:
        size = cpts[f].size
        eta = x[o:o + size].reshape(cpts[f].shape)
        o += size
        e = np.exp(eta - eta.max(axis=1, keepdims=True))
        cpts[f] = e / e.sum(axis=1, keepdims=True)
    q = 1.0 / (1.0 + np.exp(-x[o:]))
    for h, v in zip(hidden, q):
        cpts[h][_row(h)] = [1.0 - v, v]
    return model.replace(cpts=cpts)


def targets(theta: np.ndarray, soft: np.ndarray | None, calm: np.ndarray) -> np.ndarray:
    """(n, 6) q: the soft label where given, else the label's one-hot; calm rows uniform."""
    q = np.zeros((len(theta), 6))
    q[theta >= 0, theta[theta >= 0]] = 1.0
    if soft is not None:
        given = soft.sum(axis=1) > 0
        q[given] = soft[given] / soft[given].sum(axis=1, keepdims=True)
    q[calm] = 1.0 / 6
    return q


def refine(model: ExpressionModel, levels: np.ndarray, q: np.ndarray, *, alpha: float = ALPHA,
           iterations: int = MAX_ITERATIONS, evidence: str = "own",
           hidden: bool = True) -> tuple[ExpressionModel, float]:
    """The model whose tables maximise the conditional log-likelihood of ``q`` given ``levels``
    (observed on the `evidence` FAP nodes) under a prior of `alpha` pseudo-counts centred on
    `model`; returns it and the final value.  ``hidden=False`` keeps the hidden layer as it is
    and fits that evidence's FAP tables alone (the generic nodes: their hidden layer is the
    own photos')."""
    keep = q.sum(axis=1) > 0
    levels, q = np.asarray(levels)[keep], q[keep]
    centre = model
    weight = q.sum(axis=1)
    faps, free_hidden = leaf_nodes(evidence), (_HIDDEN if hidden else ())

    def objective(x):
        m = _unpack(centre, x, faps, free_hidden)
        cmap = CountMap(m.compiled, m.cpts)
        lik = m.compiled.likelihood_many(levels, evidence)
        if np.any(lik.sum(axis=1) <= 0):
            # A trial step that drives a table entry a photo needs to 0: reject it, so the line
            # search steps back (an infinite loss never satisfies its decrease condition).
            return np.inf, np.zeros_like(x)
        post = lik / lik.sum(axis=1, keepdims=True)
        loss = -float((q * np.log(np.clip(post, 1e-300, None))).sum())
        clamped = expected_counts(cmap, levels, q, evidence)
        free = expected_counts(cmap, levels, post * weight[:, None], evidence)
        grad = []
        for f in faps:
            t, t0 = m.cpts[f], centre.cpts[f]
            g = (clamped.fap[f] - t * clamped.fap[f].sum(axis=1, keepdims=True)) \
                - (free.fap[f] - t * free.fap[f].sum(axis=1, keepdims=True)) + alpha * (t0 - t)
            loss -= alpha * float((t0 * np.log(np.clip(t, 1e-300, None))).sum())
            grad.append(-g.ravel())
        gh = []
        for h in free_hidden:
            r = _row(h)
            p, p0 = m.cpts[h][r, 1], centre.cpts[h][r, 1]
            d = (clamped.yes[h][r] - p * clamped.total[h][r]) - (free.yes[h][r] - p * free.total[h][r])
            gh.append(-(d + alpha * (p0 - p)))
            loss -= alpha * (p0 * np.log(max(p, 1e-300)) + (1 - p0) * np.log(max(1 - p, 1e-300)))
        return loss, np.concatenate(grad + [np.array(gh)])

    result = minimize(objective, _pack(model, faps, free_hidden), jac=True, method="L-BFGS-B",
                      options={"maxiter": iterations})
    return _unpack(centre, result.x, faps, free_hidden), float(result.fun)


def refine_on(model: ExpressionModel, data: FapTable, *, alpha: float = ALPHA, evidence: str = "own",
              hidden: bool = True) -> ExpressionModel:
    """`refine` on a table's photos measured against `evidence`: every row, its label (soft where
    given) as the target, calm photos uniform."""
    calm = np.array([lb == NEUTRAL for lb in data.labels], dtype=bool)
    q = targets(data.theta_index(), data.soft, calm)
    return refine(model, model.discretize_array(data.values, evidence), q, alpha=alpha, evidence=evidence,
                  hidden=hidden)[0]
