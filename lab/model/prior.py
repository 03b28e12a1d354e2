"""The expert prior: Tables III and V cast into CPTs (before any data).

These numbers are our reading of the paper's qualitative tables, not measurements; the
learner (`lab.model.learn`) uses them as the starting point and as a Dirichlet prior.

* P(expression node = yes | Theta = its expression) = ONSET; 0 for any other Theta.
  ONSET < 1 leaves room for "the expression is intended but not (yet) visible", so a
  neutral face (every FAP low) is about equally likely under all six states; the onsets are
  then lowered per expression until it is exactly equally likely
  (`lab.model.calibrate`), so neutral evidence gives the uniform (= neutral) posterior.
* Groups: primary group present with the expression with GROUP_PRIMARY, auxiliary with
  GROUP_AUXILIARY (auxiliary AUs only accompany primary ones, Sec. V-A); AU nodes present
  with their group with AU_PRIMARY / AU_AUXILIARY - a primary AU is a stronger cue, which
  the paper says "is quantified by their conditional probabilities". Zero otherwise.
  An AU node Table V does not list (added for the data, `protocol.model.structure`) starts
  at AU_ADDED: the expert does not expect it, the data may say otherwise.
* FACS AU nodes: deterministic OR (structure, no parameters).
* FAP nodes: noisy-MAX over their FACS AUs. With no AU acting the FAP follows LEAK (mostly
  low: measurement noise); each acting AU independently pushes it to a level drawn from its
  push distribution, and the FAP shows the highest level any cause produces. AU25/26/27
  push FAP 3 and 5_ toward the level of `protocol.facs.MOUTH_OPENING_LEVEL`
  (slight / middle / large opening); every other AU pushes its FAPs toward high.
"""

from __future__ import annotations

import itertools

import numpy as np

from protocol.facs import MOUTH_OPENING_LEVEL, MEASURES
from protocol.model.structure import LEVELS, NODES, THETA
from protocol.vocabulary import EXPRESSIONS

ONSET = 0.7
GROUP_PRIMARY, GROUP_AUXILIARY = 0.95, 0.6
AU_PRIMARY, AU_AUXILIARY = 0.85, 0.5
AU_ADDED = 0.1
LEAK = np.array([0.85, 0.12, 0.03])
PUSH = {
    "low": np.array([0.55, 0.40, 0.05]),
    "middle": np.array([0.10, 0.65, 0.25]),
    "high": np.array([0.10, 0.30, 0.60]),
}

# Table VI (happiness, FAPU) and, for everything else, a placeholder per FAPU (the largest
# Table VI value of that unit; ES has none there, so eye-separation units get MW's).
TABLE_VI_HAPPINESS_FMAX = {"3": 213, "19": 101, "20": 101, "41": 122, "42": 122,
                           "53": 173, "54": 173, "59": 316, "60": 316}
FMAX_BY_FAPU = {"MNS": 316, "IRISD": 101, "ENS": 122, "MW": 173, "ES": 173}
# Placeholder cut points before data: fractions of the placeholder f_max of the unit.
THRESHOLD_FRACTIONS = (0.15, 0.45)
STAY = 0.95

PROVENANCE = {
    "structure": "Fig. 8 from Tables III (AU->FAP, protocol.facs.AU_FAPS) and V (expression->AU, "
                 "protocol.facs.TABLE_V), plus an auxiliary node per expression for every FACS AU Table V "
                 "gives it no node for; FACS AU nodes are deterministic ORs (protocol.model.structure).",
    "cpt.expression_au_layers": f"expert prior (lab.model.prior): onset <= {ONSET} (neutral-calibrated), groups "
                                f"{GROUP_PRIMARY}/{GROUP_AUXILIARY}, AUs {AU_PRIMARY}/{AU_AUXILIARY} "
                                f"(primary/auxiliary), links Table V lacks {AU_ADDED}, structural zeros elsewhere.",
    "cpt.fap_layer": f"expert prior: noisy-MAX, leak {LEAK.tolist()}, push distributions {dict((k, v.tolist()) for k, v in PUSH.items())}.",
    "thresholds": f"placeholder, not measured: {THRESHOLD_FRACTIONS} x the FAPU's placeholder f_max; "
                  "replace by `python -m lab.model.learn`.",
    "f_max": "Table VI for happiness (FAPs 3, 19, 20, 41, 42, 53, 54, 59, 60); elsewhere the largest "
             "Table VI value of the same FAPU (placeholder).",
    "transition": f"expert choice: stay {STAY} per frame (at 30 fps the distance to neutral halves in "
                  f"~{np.log(0.5) / np.log(STAY) / 30:.2f} s without evidence).",
}


def _noisy_max(leak: np.ndarray, pushes: list[np.ndarray]) -> np.ndarray:
    """Rows over the 2**len(pushes) parent configurations (first parent slowest)."""
    rows = []
    for config in itertools.product((0, 1), repeat=len(pushes)):
        cdf = np.cumsum(leak)
        for on, push in zip(config, pushes):
            if on:
                cdf = cdf * np.cumsum(push)
        rows.append(np.diff(np.concatenate([[0.0], cdf])))
    return np.array(rows)


def _binary(p_yes_when_parent_on: float) -> np.ndarray:
    return np.array([[1.0, 0.0], [1.0 - p_yes_when_parent_on, p_yes_when_parent_on]])


def expert_cpts() -> dict[str, np.ndarray]:
    cpts: dict[str, np.ndarray] = {}
    for node in NODES.values():
        if node.name == THETA:
            cpts[node.name] = np.full((1, len(EXPRESSIONS)), 1.0 / len(EXPRESSIONS))
        elif node.role == "expression":
            t = np.tile([1.0, 0.0], (len(EXPRESSIONS), 1))
            t[EXPRESSIONS.index(node.expression)] = [1.0 - ONSET, ONSET]
            cpts[node.name] = t
        elif node.role == "group":
            cpts[node.name] = _binary(GROUP_PRIMARY if node.primary else GROUP_AUXILIARY)
        elif node.role == "au":
            cpts[node.name] = _binary(AU_ADDED if not node.table_v else AU_PRIMARY if node.primary else AU_AUXILIARY)
        elif node.role == "facs":
            cpts[node.name] = np.array([[0.0, 1.0] if any(c) else [1.0, 0.0]
                                        for c in itertools.product((0, 1), repeat=len(node.parents))])
        else:  # fap
            pushes = []
            for parent in node.parents:
                au = NODES[parent].aus[0]
                target = MOUTH_OPENING_LEVEL.get(au, "high") if node.measure in ("3", "5_") else "high"
                pushes.append(PUSH[target])
            cpts[node.name] = _noisy_max(LEAK, pushes)
    assert all(len(LEVELS) == 3 for _ in [0])
    return cpts


def expert_f_max() -> dict[str, dict[str, float]]:
    base = {k: float(FMAX_BY_FAPU[m.fapu]) for k, m in MEASURES.items()}
    out = {e: dict(base) for e in EXPRESSIONS}
    out["happiness"].update({k: float(v) for k, v in TABLE_VI_HAPPINESS_FMAX.items()})
    return out


def expert_thresholds() -> dict[str, tuple[float, float]]:
    lo, hi = THRESHOLD_FRACTIONS
    return {k: (lo * FMAX_BY_FAPU[m.fapu], hi * FMAX_BY_FAPU[m.fapu]) for k, m in MEASURES.items()}


def expert_model():
    from lab.model.calibrate import calibrate_neutral
    from protocol.model.model import ExpressionModel
    return calibrate_neutral(ExpressionModel(expert_cpts(), expert_thresholds(), expert_f_max(), STAY, PROVENANCE))
