"""Exact inference for the expression model, precompiled into a few numpy arrays.

Why hand-written (the project's own contribution, checked against pyAgrum in the tests):
the analyzer runs it every frame and the budget is 1 ms, far below a generic junction-tree
call. The model's structure makes exact inference a small sum:

* an expression node can be "yes" only under its own Theta state, a group only when its
  expression node is "yes", an AU node only when its group is "yes" (structural zeros,
  checked on load), and the FACS AU nodes are deterministic ORs; so given Theta = t every
  hidden node outside t's subtree is "no";
* a *branch* of t fixes its expression node and groups (expression off; or on with each of
  its <= 2 groups on or off): given the branch, t's AU nodes are independent coins;
* a FAP depends only on its FACS AUs, so t's AU nodes fall into *components* (two nodes are
  connected when they share a FACS AU or both reach one FAP; the mouth's AUs 10, 12, 16, 20,
  24-27 form the largest, 2**8 configurations), and every FAP belongs to one component (or,
  untouched by t's nodes, to t's "rest": all its parents off).

Then, exactly (Eq. 7 with the sum over the hidden layer done in closed form):

    P(e | t) = sum_b pi_b  prod_C  sum_{x in C} W_bC(x) prod_{j in C} P(e_j | FACS AUs of x)

with pi_b the branch's probability and W_bC(x) the probability of the component's AU nodes
being x in that branch.  ``x`` runs over <= 400 component configurations in all, and the
same arrays give the synthesis end's P(FAP_j = level | t) (Eq. 10).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from protocol.model.structure import EVIDENCE, FAP_NODES, NODES, THETA, leaf_nodes, subtree
from protocol.vocabulary import EXPRESSION_ABBREVIATIONS, EXPRESSIONS

MISSING = 3  # level index of an unobserved FAP in the compiled table
_LEVELS = 3


class StructureError(ValueError):
    """The model's tables break a structural zero the exact fast inference relies on."""


@dataclass(frozen=True)
class Component:
    """AU nodes of one expression's subtree that share FAPs, and the FAPs they reach.

    nodes: hidden AU node names; configs: (2**k, k) 0/1 of those nodes (row 0: all off);
    faps: indices into FAP_NODES; rows: (len(faps), 2**k) the CPT row of each FAP per config."""

    theta: int
    nodes: tuple[str, ...]
    configs: np.ndarray
    faps: np.ndarray
    rows: np.ndarray


@dataclass(frozen=True)
class Branch:
    """An expression node and group states of one subtree: ``groups`` None = expression off."""

    theta: int
    groups: dict[str, int] | None
    probability: float  # pi_b = P(branch | Theta = theta)


def _check_rows_off(name: str, table: np.ndarray, rows: list[int], why: str) -> None:
    for r in rows:
        if not (table[r, 0] == 1.0 and table[r, 1] == 0.0):
            raise StructureError(f"{name}: P({name}=yes | {why}) must be 0, got {table[r, 1]!r}")


def _components(t: int) -> list[Component]:
    """Connected components of expression t's AU nodes (union-find), plus t's rest."""
    aus = [n for n in subtree(EXPRESSIONS[t]) if NODES[n].role == "au"]
    root = {n: n for n in aus}

    def find(n):
        while root[n] != n:
            root[n] = root[root[n]]
            n = root[n]
        return n

    holders: dict[int, list[str]] = {}
    for n in aus:
        for au in NODES[n].aus:
            holders.setdefault(au, []).append(n)
    linked = [ns for ns in holders.values()]
    linked += [[n for p in NODES[f].parents for n in holders.get(NODES[p].aus[0], [])] for f in FAP_NODES]
    for group in linked:
        for n in group[1:]:
            root[find(n)] = find(group[0])
    out, covered = [], set()
    for r in dict.fromkeys(find(n) for n in aus):
        members = tuple(n for n in aus if find(n) == r)
        configs = np.array(list(itertools.product((0, 1), repeat=len(members))), dtype=np.int8)
        facs = {au: np.zeros(len(configs), dtype=np.int64) for au in {a for m in members for a in NODES[m].aus}}
        for c, m in enumerate(members):
            for au in NODES[m].aus:
                facs[au] |= configs[:, c]
        faps = [j for j, f in enumerate(FAP_NODES) if any(NODES[p].aus[0] in facs for p in NODES[f].parents)]
        out.append(Component(t, members, configs, np.array(faps, dtype=np.int64), _rows(faps, facs, len(configs))))
        covered |= set(faps)
    rest = [j for j in range(len(FAP_NODES)) if j not in covered]
    if rest:
        out.append(Component(t, (), np.zeros((1, 0), dtype=np.int8), np.array(rest, dtype=np.int64),
                             np.zeros((len(rest), 1), dtype=np.int64)))
    return out


def _rows(faps: list[int], facs: dict[int, np.ndarray], n: int) -> np.ndarray:
    """CPT row (first parent most significant) of each FAP under each configuration."""
    rows = np.zeros((len(faps), n), dtype=np.int64)
    for i, j in enumerate(faps):
        for p in NODES[FAP_NODES[j]].parents:
            rows[i] = rows[i] * 2 + facs.get(NODES[p].aus[0], 0)
    return rows


def _branches(t: int, cpts: dict[str, np.ndarray]) -> list[Branch]:
    expr = EXPRESSION_ABBREVIATIONS[EXPRESSIONS[t]]
    onset = float(cpts[expr][t, 1])
    groups = [n for n in subtree(EXPRESSIONS[t]) if NODES[n].role == "group"]
    out = [Branch(t, None, 1.0 - onset)]
    for states in itertools.product((0, 1), repeat=len(groups)):
        p = onset * np.prod([cpts[g][1, s] for g, s in zip(groups, states)])
        out.append(Branch(t, dict(zip(groups, states)), float(p)))
    return out


def node_weights(component: Component, branch: Branch, cpts: dict[str, np.ndarray]) -> np.ndarray:
    """(2**k,) W_bC(x): probability of each configuration of the component's nodes in the branch."""
    w = np.ones(len(component.configs))
    for c, name in enumerate(component.nodes):
        on = branch.groups is not None and branch.groups[NODES[name].parents[0]] == 1
        p = float(cpts[name][1, 1]) if on else 0.0
        w *= np.where(component.configs[:, c] == 1, p, 1.0 - p)
    return w


class CompiledModel:
    def __init__(self, cpts: dict[str, np.ndarray]):
        self._validate(cpts)
        self.components = [c for t in range(len(EXPRESSIONS)) for c in _components(t)]
        self.branches = [b for t in range(len(EXPRESSIONS)) for b in _branches(t, cpts)]
        self._compile_factors(cpts)
        self._compile_mixture(cpts)
        self.fap_given_theta = self._fap_marginals(cpts)  # (6, n_fap, 3): the synthesis end's whole model

    # ---- compilation ------------------------------------------------------------------
    def _compile_factors(self, cpts) -> None:
        """One flat table of P(FAP_j = level | row) per evidence set (own, generic: the same
        parents, so the same rows), and per component configuration the indices of the table
        entries whose product is its leaf likelihood."""
        self.n_rows = np.array([cpts[f].shape[0] for f in FAP_NODES])
        self.table_offset = np.concatenate([[0], np.cumsum(4 * self.n_rows)[:-1]])
        self.tables = {}
        for evidence in EVIDENCE:
            flat = []
            for f in leaf_nodes(evidence):
                t = np.ones((4, cpts[f].shape[0]))
                t[:_LEVELS] = cpts[f].T
                flat.append(t.ravel())
            self.tables[evidence] = np.concatenate(flat)
        fap, row, start = [], [], []
        self.config_offset = []  # first global configuration index of each component
        for comp in self.components:
            self.config_offset.append(len(start))
            for x in range(len(comp.configs)):
                start.append(len(fap))
                fap += comp.faps.tolist()
                row += comp.rows[:, x].tolist()
        self.n_configs = len(start)
        self._fac_fap = np.array(fap, dtype=np.int64)
        self._fac_base = self.table_offset[self._fac_fap] + np.array(row, dtype=np.int64)
        self._fac_stride = self.n_rows[self._fac_fap]
        self._fac_start = np.array(start, dtype=np.int64)

    def _compile_mixture(self, cpts) -> None:
        """Entries (weight, configuration) summed per (branch, component), multiplied per branch,
        weighted by pi_b and summed per Theta."""
        weight, config, bc_start, b_start, prob, theta_start = [], [], [], [], [], []
        for b in self.branches:
            if b.theta == len(theta_start):
                theta_start.append(len(b_start))
            b_start.append(len(bc_start))
            prob.append(b.probability)
            for comp, offset in zip(self.components, self.config_offset):
                if comp.theta != b.theta:
                    continue
                w = node_weights(comp, b, cpts)
                keep = np.flatnonzero(w > 0)
                bc_start.append(len(weight))
                weight += w[keep].tolist()
                config += (offset + keep).tolist()
        self._mix_weight = np.array(weight)
        self._mix_config = np.array(config, dtype=np.int64)
        self._bc_start = np.array(bc_start, dtype=np.int64)
        self._b_start = np.array(b_start, dtype=np.int64)
        self.branch_probability = np.array(prob)
        self._theta_start = np.array(theta_start, dtype=np.int64)
        self.branch_theta = np.array([b.theta for b in self.branches])

    def _fap_marginals(self, cpts) -> np.ndarray:
        out = np.zeros((len(EXPRESSIONS), len(FAP_NODES), _LEVELS))
        for b in self.branches:
            for comp in self.components:
                if comp.theta != b.theta:
                    continue
                w = node_weights(comp, b, cpts)
                for i, j in enumerate(comp.faps):
                    out[b.theta, j] += b.probability * (w @ cpts[FAP_NODES[j]][comp.rows[i]])
        return out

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
        assert NODES[THETA].role == "theta"

    # ---- inference --------------------------------------------------------------------
    def config_likelihood(self, levels: np.ndarray, evidence: str = "own") -> np.ndarray:
        """(n, n_configs) prod_{j in C} P(e_j | FACS AUs of x) for every component configuration
        x; ``levels`` (n, n_fap) ints, -1 = unobserved, observed on the `evidence` FAP nodes."""
        lv = np.asarray(levels)
        lv = np.where(lv < 0, MISSING, lv)
        entries = self.tables[evidence][self._fac_base + lv[:, self._fac_fap] * self._fac_stride]
        return np.multiply.reduceat(entries, self._fac_start, axis=1)

    def soft_config_likelihood(self, q: np.ndarray, evidence: str = "own") -> np.ndarray:
        """As `config_likelihood` for soft (virtual) evidence: ``q`` (n, n_fap, 3), the weight of each
        FAP's levels (an unobserved FAP: all ones, since every CPT row sums to 1); each factor is
        sum_l q_jl P(FAP_j = l | FACS AUs of x).  One-hot q is the hard evidence exactly."""
        table = self.tables[evidence]
        q = np.asarray(q, dtype=np.float64)
        entries = sum(q[:, self._fac_fap, lv] * table[self._fac_base + lv * self._fac_stride] for lv in range(_LEVELS))
        return np.multiply.reduceat(entries, self._fac_start, axis=1)

    def soft_likelihood_many(self, q: np.ndarray, evidence: str = "own") -> np.ndarray:
        """P(e | Theta), (n, 6), of soft evidence ``q`` (n, n_fap, 3) (`soft_config_likelihood`)."""
        return self._over_theta(self._mixed(self.soft_config_likelihood(q, evidence)))

    def branch_likelihood(self, levels: np.ndarray, evidence: str = "own") -> np.ndarray:
        """(n, n_branches) P(e | branch) = prod_C sum_x W_bC(x) L_C(x)."""
        return self._mixed(self.config_likelihood(levels, evidence))

    def _mixed(self, leaf: np.ndarray) -> np.ndarray:
        mixed = np.add.reduceat(leaf[:, self._mix_config] * self._mix_weight, self._bc_start, axis=1)
        return np.multiply.reduceat(mixed, self._b_start, axis=1)

    def likelihood_many(self, levels: np.ndarray, evidence: str = "own") -> np.ndarray:
        """P(e | Theta) for many frames, (n, 6)."""
        return self._over_theta(self.branch_likelihood(levels, evidence))

    def _over_theta(self, branches: np.ndarray) -> np.ndarray:
        """(n, n_branches) P(e | branch) -> (n, 6) P(e | Theta) = sum_b pi_b P(e | b) per Theta."""
        return np.add.reduceat(branches * self.branch_probability, self._theta_start, axis=1)

    def likelihood(self, levels: np.ndarray, evidence: str = "own") -> np.ndarray:
        """P(e | Theta) for one frame, (6,); ``levels`` (n_fap,) ints, -1 = unobserved."""
        return self.likelihood_many(np.asarray(levels)[None], evidence)[0]
