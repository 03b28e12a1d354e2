"""Exact inference for the expression model, precompiled into a few numpy arrays.

Why hand-written (the project's own contribution, checked against pyAgrum in the tests):
the analyzer runs it every frame and the budget is 1 ms, far below a generic junction-tree
call. The model's structure makes exact inference a small sum:

* an expression node can be "yes" only under its own Theta state, a group only when its
  expression node is "yes", an AU node only when its group is "yes" (structural zeros,
  checked on load), and the FACS AU nodes are deterministic ORs;
* so given Theta = theta, every hidden node outside theta's subtree is "no", and the
  hidden layer has at most 2**12 joint states (anger: 1 expression + 2 group + 9 AU nodes),
  of which ~1100 have nonzero probability over all six expressions.

We enumerate those configurations c once, with their weights w_c = P(c | theta), and the
table ``T[j, level, c] = P(FAP_j = level | FACS AUs of c)`` (level 3 = unobserved -> 1).
Then, exactly (Eq. 7 with the sum over the hidden layer done in closed form):

    P(e | theta) = sum_{c in theta} w_c * prod_j T[j, e_j, c]
    P(FAP_j = l | theta) = sum_{c in theta} w_c * T[j, l, c]      (synthesis, Eq. 10)
"""

from __future__ import annotations

import itertools

import numpy as np

from protocol.model.structure import FAP_NODES, NODES, THETA, subtree
from protocol.vocabulary import EXPRESSIONS

MISSING = 3  # level index of an unobserved FAP in the compiled table
_ROWS_PER_BLOCK = 128  # frames per pass of `config_likelihood`: 128 x ~1100 configurations ~ 1 MB


class StructureError(ValueError):
    """The model's tables break a structural zero the exact fast inference relies on."""


def _check_rows_off(name: str, table: np.ndarray, rows: list[int], why: str) -> None:
    for r in rows:
        if not (table[r, 0] == 1.0 and table[r, 1] == 0.0):
            raise StructureError(f"{name}: P({name}=yes | {why}) must be 0, got {table[r, 1]!r}")


class CompiledModel:
    def __init__(self, cpts: dict[str, np.ndarray]):
        self._validate(cpts)
        hidden = [n for n in NODES.values() if n.role in ("expression", "group", "au", "facs")]
        self.hidden_names = tuple(n.name for n in hidden)
        col = {name: i for i, name in enumerate(self.hidden_names)}
        theta_of, weights, values = [], [], []
        for t, expr in enumerate(EXPRESSIONS):
            sub = subtree(expr)
            bits = np.array(list(itertools.product((0, 1), repeat=len(sub))), dtype=np.int8)
            w = np.ones(len(bits))
            local = {name: bits[:, i] for i, name in enumerate(sub)}
            for name in sub:
                node = NODES[name]
                parent_value = np.full(len(bits), t) if node.parents[0] == THETA else local[node.parents[0]]
                w *= cpts[name][parent_value, local[name]]
            keep = w > 0
            v = np.zeros((int(keep.sum()), len(hidden)), dtype=np.int8)
            for name in sub:
                v[:, col[name]] = local[name][keep]
            for node in hidden:
                if node.role == "facs":  # deterministic OR (validated)
                    v[:, col[node.name]] = v[:, [col[p] for p in node.parents]].max(axis=1)
            theta_of.append(np.full(len(v), t))
            weights.append(w[keep])
            values.append(v)
        self.theta_of = np.concatenate(theta_of)
        self.weights = np.concatenate(weights)
        self.values = np.concatenate(values)  # (N, n_hidden) 0/1 of every hidden node
        self.starts = np.searchsorted(self.theta_of, np.arange(len(EXPRESSIONS)))
        n = len(self.weights)
        # Row of each FAP's CPT that configuration c selects (first parent = most significant bit).
        self.fap_rows = np.zeros((len(FAP_NODES), n), dtype=np.int64)
        self.table = np.ones((len(FAP_NODES), 4, n))
        for j, name in enumerate(FAP_NODES):
            for p in NODES[name].parents:
                self.fap_rows[j] = self.fap_rows[j] * 2 + self.values[:, col[p]]
            self.table[j, :3, :] = cpts[name][self.fap_rows[j]].T
        self.col = col
        # Flattened view for one-gather-per-frame likelihoods: row j*4 + level.
        self._flat = self.table.reshape(len(FAP_NODES) * 4, n)
        self._offsets = np.arange(len(FAP_NODES)) * 4
        # P(FAP_j = level | theta), (6, n_fap, 3): the synthesis end's whole model.
        self.fap_given_theta = np.stack([
            np.add.reduceat(self.weights * self.table[j, :3, :], self.starts, axis=1).T
            for j in range(len(FAP_NODES))
        ], axis=1)

    @staticmethod
    def _validate(cpts: dict[str, np.ndarray]) -> None:
        for node in NODES.values():
            table = cpts[node.name]
            if node.role == "expression":
                k = EXPRESSIONS.index(node.expression)  # type: ignore[arg-type]
                _check_rows_off(node.name, table, [t for t in range(len(EXPRESSIONS)) if t != k],
                                f"Theta != {node.expression}")
            elif node.role in ("group", "au"):
                _check_rows_off(node.name, table, [0], f"{node.parents[0]}=no")
            elif node.role == "facs":
                for r, config in enumerate(itertools.product((0, 1), repeat=len(node.parents))):
                    want = [0.0, 1.0] if any(config) else [1.0, 0.0]
                    if list(table[r]) != want:
                        raise StructureError(f"{node.name} must be the deterministic OR of {node.parents}")

    def levels_index(self, levels: np.ndarray) -> np.ndarray:
        """Levels (n_fap,) with -1 for unobserved -> row indices into the flattened table."""
        lv = np.where(levels < 0, MISSING, levels)
        return self._offsets + lv

    def likelihood(self, levels: np.ndarray) -> np.ndarray:
        """P(e | Theta) for one frame, (6,); ``levels`` (n_fap,) ints, -1 = unobserved."""
        rows = self._flat[self.levels_index(levels)]
        joint = self.weights * rows.prod(axis=0)
        return np.add.reduceat(joint, self.starts)

    def config_likelihood(self, levels: np.ndarray) -> np.ndarray:
        """P(e | c) * w_c for many frames, (n, N); ``levels`` (n, n_fap). Used by EM."""
        levels = np.asarray(levels)
        lv = np.where(levels < 0, MISSING, levels)
        out = np.tile(self.weights, (len(levels), 1))
        for start in range(0, len(out), _ROWS_PER_BLOCK):  # a block stays in cache over the 33 products
            block, block_lv = out[start:start + _ROWS_PER_BLOCK], lv[start:start + _ROWS_PER_BLOCK]
            for j in range(len(FAP_NODES)):
                block *= self.table[j][block_lv[:, j]]
        return out

    def likelihood_many(self, levels: np.ndarray) -> np.ndarray:
        """P(e | Theta) for many frames, (n, 6)."""
        return np.add.reduceat(self.config_likelihood(levels), self.starts, axis=1)
