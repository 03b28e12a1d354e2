"""Expected counts of the model's tables given FAP evidence: EM's E-step, and the gradient of
the conditional likelihood (`lab.model.discriminative`).

For frames e_n with weights rho[n, t] over Theta (a label's one-hot, a soft label, or the
posterior P(t | e_n)), the expected number of times each CPT entry is "used":

* FAP tables: N_j[row, level] = sum_n sum_t rho[n, t] P(row_j = row | e_n, t) [e_nj = level];
* hidden coins (onsets, groups, AU nodes): the expected count of "yes" and of "parent yes".

Computed exactly on the compiled model's branches and components (`protocol.model.compiled`):
the posterior of a branch b of t is pi_b P(e | b) / P(e | t), and of a component's
configuration x within the branch W_bC(x) L_C(x) / sum_x' W_bC(x') L_C(x').
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from protocol.model.compiled import CompiledModel, node_weights
from protocol.model.structure import FAP_NODES, NODES, leaf_nodes

_LEVELS = 3


@dataclass
class Counts:
    fap: dict[str, np.ndarray]  # FAP node -> (rows, 3) expected counts
    yes: dict[str, np.ndarray]  # hidden node -> (rows,) expected "yes" per parent row
    total: dict[str, np.ndarray]  # hidden node -> (rows,) expected parent-row count
    loglik: float  # sum_n log sum_t rho[n, t] P(e_n | t) (rho as given)


class CountMap:
    """The index arrays that turn per-entry posteriors into table counts, built once per model."""

    def __init__(self, c: CompiledModel, cpts: dict[str, np.ndarray]):
        self.c = c
        n_entries = len(c._mix_weight)
        bc_of_entry = np.repeat(np.arange(len(c._bc_start)), np.diff(np.append(c._bc_start, n_entries)))
        b_of_bc = np.repeat(np.arange(len(c._b_start)), np.diff(np.append(c._b_start, len(c._bc_start))))
        self.entry_bc = bc_of_entry
        self.entry_branch = b_of_bc[bc_of_entry]
        # entry -> configuration (sparse one-hot) for the configuration masses
        self.entry_to_config = sparse.csr_matrix(
            (np.ones(n_entries), (np.arange(n_entries), c._mix_config)), shape=(n_entries, c.n_configs))
        # factor f = (configuration, FAP j, row): where its counts go in a flat (sum_j rows_j * 3) array
        n_fac = len(c._fac_fap)
        cfg_of_fac = np.repeat(np.arange(c.n_configs), np.diff(np.append(c._fac_start, n_fac)))
        rows = c._fac_base - c.table_offset[c._fac_fap]
        self.count_offset = np.concatenate([[0], np.cumsum(c.n_rows * _LEVELS)[:-1]])
        self.fac_config, self.fac_fap = cfg_of_fac, c._fac_fap
        self.fac_target = self.count_offset[c._fac_fap] + rows * _LEVELS
        # hidden coins: which entries / branches count for which node
        self._hidden_maps(c, cpts)

    def _hidden_maps(self, c: CompiledModel, cpts) -> None:
        """Per hidden node, a (branches,) 'parent yes' indicator and a (entries,) 'yes' indicator."""
        names = [n for n, node in NODES.items() if node.role in ("expression", "group", "au")]
        self.hidden = names
        col = {n: i for i, n in enumerate(names)}
        n_b, n_e = len(c.branches), len(c._mix_weight)
        parent_yes = np.zeros((n_b, len(names)))
        yes_branch = np.zeros((n_b, len(names)))
        for b_i, b in enumerate(c.branches):
            expr = [n for n in names if NODES[n].role == "expression" and NODES[n].expression == _expr(b.theta)][0]
            parent_yes[b_i, col[expr]] = 1.0
            yes_branch[b_i, col[expr]] = float(b.groups is not None)
            for g, s in (b.groups or {}).items():
                parent_yes[b_i, col[g]] = 1.0
                yes_branch[b_i, col[g]] = float(s)
                for n in names:
                    if NODES[n].role == "au" and NODES[n].parents[0] == g and s == 1:
                        parent_yes[b_i, col[n]] = 1.0
        yes_entry = sparse.lil_matrix((n_e, len(names)))
        comp_of_bc = []
        for b in c.branches:
            comp_of_bc += [k for k, comp in enumerate(c.components) if comp.theta == b.theta]
        for e in range(n_e):
            comp = c.components[comp_of_bc[self.entry_bc[e]]]
            x = c._mix_config[e] - c.config_offset[comp_of_bc[self.entry_bc[e]]]
            for i, name in enumerate(comp.nodes):
                if comp.configs[x, i]:
                    yes_entry[e, col[name]] = 1.0
        self.parent_yes, self.yes_branch, self.yes_entry = parent_yes, yes_branch, yes_entry.tocsr()


def _expr(theta: int) -> str:
    from protocol.vocabulary import EXPRESSIONS
    return EXPRESSIONS[theta]


def expected_counts(cmap: CountMap, levels: np.ndarray, rho: np.ndarray, evidence: str = "own") -> Counts:
    """Expected counts of every table entry for frames ``levels`` (n, n_fap) observed on the
    `evidence` FAP nodes, weighted by ``rho`` (n, 6) over Theta (rows need not sum to 1; a
    row's weight scales its counts).  ``fap`` holds the counts of that evidence's nodes."""
    c = cmap.c
    leaf = c.config_likelihood(levels, evidence)  # (n, configs)
    mixed = np.add.reduceat(leaf[:, c._mix_config] * c._mix_weight, c._bc_start, axis=1)  # (n, bc)
    branch = np.multiply.reduceat(mixed, c._b_start, axis=1) * c.branch_probability  # (n, B): pi_b P(e | b)
    per_theta = np.add.reduceat(branch, c._theta_start, axis=1)  # (n, 6): P(e | t)
    if np.any(per_theta <= 0):
        raise ValueError("a frame has zero probability under the model")
    wb = branch / per_theta[:, c.branch_theta] * rho[:, c.branch_theta]  # (n, B)
    # A component whose every configuration has zero likelihood (a table entry driven to 0) has a
    # branch of weight 0: its entries count nothing (not 0/0).
    denom = mixed[:, cmap.entry_bc]
    entry = np.divide(wb[:, cmap.entry_branch] * c._mix_weight * leaf[:, c._mix_config], denom,
                      out=np.zeros_like(denom), where=denom > 0)
    config_mass = np.asarray((cmap.entry_to_config.T @ entry.T).T)  # (n, configs)
    lv = np.asarray(levels)
    seen = np.zeros((len(lv), len(FAP_NODES) * _LEVELS))
    for level in range(_LEVELS):
        seen[:, level::_LEVELS] = lv == level
    per_config = config_mass.T @ seen  # (configs, n_fap * 3)
    flat = np.zeros(int(cmap.count_offset[-1] + c.n_rows[-1] * _LEVELS))
    for level in range(_LEVELS):
        np.add.at(flat, cmap.fac_target + level, per_config[cmap.fac_config, cmap.fac_fap * _LEVELS + level])
    fap = {name: flat[o:o + r * _LEVELS].reshape(r, _LEVELS)
           for name, o, r in zip(leaf_nodes(evidence), cmap.count_offset, c.n_rows)}
    wsum = wb.sum(axis=0)
    entry_sum = entry.sum(axis=0)
    yes_h = wsum @ cmap.yes_branch + cmap.yes_entry.T @ entry_sum
    tot_h = wsum @ cmap.parent_yes
    yes, total = {}, {}
    for i, name in enumerate(cmap.hidden):
        node = NODES[name]
        rows = 6 if node.role == "expression" else 2
        y, t = np.zeros(rows), np.zeros(rows)
        r = _row_of(name)
        # AU nodes: 'yes' counted from the entries (their group on); expression/group from branches
        y[r] = yes_h[i]
        t[r] = tot_h[i]
        yes[name], total[name] = y, t
    loglik = float(np.log((per_theta * rho).sum(axis=1) / np.maximum(rho.sum(axis=1), 1e-300)).sum())
    return Counts(fap, yes, total, loglik)


def _row_of(name: str) -> int:
    """The CPT row a hidden node's counts belong to: its own Theta (expression nodes), parent 'yes'."""
    from protocol.vocabulary import EXPRESSIONS
    node = NODES[name]
    return EXPRESSIONS.index(node.expression) if node.role == "expression" else 1
