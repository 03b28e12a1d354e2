"""Expected counts (EM's E-step, the discriminative gradient) against finite differences."""

import numpy as np

from lab.model.counts import CountMap, expected_counts
from protocol.model.structure import FAP_NODES, NODES
from protocol.vocabulary import EXPRESSIONS


def _loglik(model, levels, theta):
    return float(np.log(model.compiled.likelihood_many(levels)[np.arange(len(theta)), theta]).sum())


def _with_row(model, name, row, values):
    cpts = {n: np.array(t) for n, t in model.cpts.items()}
    cpts[name][row] = values
    return model.replace(cpts=cpts)


def test_counts_are_the_gradient_of_the_log_likelihood(model, rng):
    theta = rng.integers(0, 6, 40)
    levels = rng.integers(0, 3, (40, len(FAP_NODES)))
    levels[rng.random(levels.shape) < 0.2] = -1
    c = expected_counts(CountMap(model.compiled, model.cpts), levels, np.eye(6)[theta])
    assert np.isclose(c.loglik, _loglik(model, levels, theta))
    eps = 1e-3
    # a FAP table entry, in log-odds: d loglik / d eta[r, l] = N[r, l] - T[r, l] N[r, .]
    name, r, lv = "FAP59", 1, 2
    table = model.cpts[name]
    def shifted(d):
        eta = np.log(table[r]).copy()
        eta[lv] += d
        return _with_row(model, name, r, np.exp(eta) / np.exp(eta).sum())
    numeric = (_loglik(shifted(eps), levels, theta) - _loglik(shifted(-eps), levels, theta)) / (2 * eps)
    analytic = c.fap[name][r, lv] - table[r, lv] * c.fap[name][r].sum()
    assert abs(numeric - analytic) < 1e-3 * max(1.0, abs(analytic))
    # hidden coins (an added link, a Table V link, a group, an onset), in log-odds: yes - p * total
    for name in ("D4", "H12", "SDA", "ANG"):
        row = EXPRESSIONS.index(NODES[name].expression) if NODES[name].role == "expression" else 1
        p = model.cpts[name][row, 1]
        def coin(d):
            b = np.log(p / (1 - p)) + d
            q = 1 / (1 + np.exp(-b))
            return _with_row(model, name, row, [1 - q, q])
        numeric = (_loglik(coin(eps), levels, theta) - _loglik(coin(-eps), levels, theta)) / (2 * eps)
        analytic = c.yes[name][row] - p * c.total[name][row]
        assert abs(numeric - analytic) < 1e-3 * max(1.0, abs(analytic)), name


def test_calm_photos_teach_the_no_au_rows(model, rng):
    from lab.model.learn import fit_cpts
    theta = rng.integers(0, 6, 60)
    levels = rng.integers(0, 3, (60, len(FAP_NODES)))
    calm = np.zeros((300, len(FAP_NODES)), dtype=int)
    calm[:, FAP_NODES.index("FAP19")] = 1  # calm faces whose upper lids read "middle"
    without, _ = fit_cpts(levels, theta, model, iterations=3, strength=5.0)
    with_calm, _ = fit_cpts(levels, theta, model, iterations=3, strength=5.0, calm_levels=calm)
    assert with_calm.cpts["FAP19"][0, 1] > without.cpts["FAP19"][0, 1] + 0.3  # the leak row learns it
    assert with_calm.cpts["FAP3"][0, 0] > without.cpts["FAP3"][0, 0]  # and that calm mouths stay low
    assert np.allclose(with_calm.cpts["HAP"], without.cpts["HAP"], atol=0.05)  # onsets barely move
