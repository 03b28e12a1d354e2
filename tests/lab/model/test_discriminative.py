"""The discriminative refinement: it raises the conditional likelihood of the labels and, for the
generic nodes, touches nothing else; the expected counts stay finite when a table entry is 0."""

import numpy as np

from lab.model.counts import CountMap, expected_counts
from lab.model.discriminative import refine, targets
from lab.model.sampling import sample_levels
from protocol.model.structure import GENERIC_FAP_NODES


def _conditional_loglik(model, levels, q, evidence):
    lik = model.compiled.likelihood_many(levels, evidence)
    return float((q * np.log(lik / lik.sum(axis=1, keepdims=True))).sum())


def test_generic_refinement_fits_its_tables_alone(model, rng):
    theta = rng.integers(0, 6, 300)
    levels = sample_levels(model, theta, rng)  # read as generic-measured photos
    calm = np.zeros(300, dtype=bool)
    calm[:30] = True
    theta[calm] = -1
    q = targets(theta, None, calm)
    refined, _ = refine(model, levels, q, alpha=5.0, iterations=30, evidence="generic", hidden=False)
    before = _conditional_loglik(model, levels, q, "generic")
    assert _conditional_loglik(refined, levels, q, "generic") > before + 1.0
    changed = {n for n in model.cpts if not np.array_equal(model.cpts[n], refined.cpts[n])}
    assert changed and changed <= set(GENERIC_FAP_NODES)  # own nodes and the hidden layer as they were
    assert np.array_equal(refined.compiled.likelihood_many(levels, "own"), model.compiled.likelihood_many(levels, "own"))


def test_counts_stay_finite_when_a_table_entry_is_zero(model, rng):
    # P(FAP59 high | no AU acts) = 0: a frame with 59 high has zero likelihood in every branch
    # where its AUs are off (the expression node off), and those branches must count nothing.
    cpts = {n: np.array(t) for n, t in model.cpts.items()}
    cpts["FAP59"][0] = [0.5, 0.5, 0.0]
    zeroed = model.replace(cpts=cpts)
    theta = rng.integers(0, 6, 50)
    levels = sample_levels(model, theta, rng)
    levels[:10, list(zeroed.measure_keys).index("59")] = 2
    counts = expected_counts(CountMap(zeroed.compiled, zeroed.cpts), levels, np.eye(6)[theta])
    assert all(np.isfinite(t).all() for t in counts.fap.values())
    assert all(np.isfinite(v).all() for v in counts.yes.values())


def test_a_trial_step_that_leaves_a_photo_impossible_is_rejected_not_an_error(model, rng, monkeypatch):
    """L-BFGS's line search may try tables so sharp that some photo's every FAP level is
    (numerically) impossible: that trial must read as an infinite loss, which the search steps
    back from, instead of stopping the whole build (it did on a fold of tcce_dev alone)."""
    import lab.model.discriminative as discriminative

    theta = rng.integers(0, 6, 60)
    levels = sample_levels(model, theta, rng)
    q = targets(theta, None, np.zeros(60, dtype=bool))
    real_minimize, trials = discriminative.minimize, []

    def minimize(fun, x0, **kwargs):
        trials.append(fun(1000.0 * x0))  # every table row one-hot at its largest entry
        return real_minimize(fun, x0, **kwargs)

    monkeypatch.setattr(discriminative, "minimize", minimize)
    refined, value = refine(model, levels, q, iterations=5, evidence="generic", hidden=False)
    loss, grad = trials[0]
    assert loss == np.inf and not grad.any()
    assert np.isfinite(value)
