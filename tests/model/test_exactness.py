"""The hand-written filter and synthesis map equal pyAgrum's exact inference on the BIF."""

import numpy as np
import pyagrum as gum

from protocol.model import ExpressionFilter, FapSynthesizer
from lab.model.sampling import sample_levels, levels_to_values
from protocol.model.structure import FAP_NODES, GENERIC_FAP_NODES, MEASURE_KEYS, NODES
from tests.model.reference import fap_marginals, load_bn, posterior_theta


def test_bif_round_trip_read_by_pyagrum(model, tmp_path):
    bn = load_bn(model, tmp_path)
    assert set(bn.names()) == set(NODES)
    for name, node in NODES.items():
        assert {bn.variable(p).name() for p in bn.parents(name)} == set(node.parents)
        cpt = bn.cpt(name)
        # toarray()'s axes run over cpt.names in reverse order: ask for (parents..., child).
        arr = cpt.reorganize([name] + list(reversed(node.parents))).toarray()
        np.testing.assert_array_equal(arr.reshape(model.cpts[name].shape), model.cpts[name])


def test_filter_step_equals_pyagrum_with_missing_evidence(model, tmp_path, rng):
    model = model.replace(evidence_weight=1.0, frame_evidence_weight=1.0)  # the plain BN posterior (tempering: below)
    bn = load_bn(model, tmp_path)
    theta = rng.integers(0, 6, 12)
    levels = sample_levels(model, theta, rng).astype(int)
    levels[rng.random(levels.shape) < 0.35] = -1  # missing FAPs are unobserved, not "low"
    levels[:, [MEASURE_KEYS.index("41"), MEASURE_KEYS.index("42")]] = -1
    levels[0] = -1  # nothing observed at all
    f = ExpressionFilter(model)
    previous = f.posterior
    for lv in levels:
        mine = f.update_levels(lv)
        prior = model.predict(previous)
        ref = posterior_theta(bn, prior, lv)
        np.testing.assert_allclose(mine, ref, atol=1e-9, rtol=0)
        previous = mine


def test_update_with_values_matches_levels(model, rng):
    theta = rng.integers(0, 6, 5)
    levels = sample_levels(model, theta, rng)
    values = levels_to_values(model, levels, rng)
    np.testing.assert_array_equal(model.discretize_array(values), levels)
    a, b = ExpressionFilter(model), ExpressionFilter(model)
    for lv, v in zip(levels, values):
        d = {k: float(x) for k, x in zip(MEASURE_KEYS, v)}
        np.testing.assert_array_equal(a.update(d), b.update_levels(lv))


def test_synthesis_linear_map_equals_full_inference(model, tmp_path, rng):
    bn = load_bn(model, tmp_path)
    s = FapSynthesizer(model)
    for p in [np.full(6, 1 / 6), np.eye(6)[2], rng.dirichlet(np.ones(6)), rng.dirichlet(np.ones(6) * 0.3)]:
        marg = fap_marginals(bn, p)
        ref = marg @ np.array([0.0, 0.5, 1.0])
        np.testing.assert_allclose(s.probabilities(p), ref, atol=1e-9, rtol=0)
        np.testing.assert_allclose(p @ model.compiled.fap_given_theta.transpose(1, 0, 2), marg, atol=1e-9, rtol=0)


def test_virtual_evidence_on_theta_gives_the_same_map(model, tmp_path, rng):
    """Soft evidence (a likelihood on Theta) under a uniform prior is the same as a prior."""
    bn = load_bn(model, tmp_path)
    p = rng.dirichlet(np.ones(6))
    bn.cpt("Theta").fillWith([1 / 6] * 6)  # the file's 1/6 is float32-rounded
    ie = gum.LazyPropagation(bn)
    ie.addEvidence("Theta", p.tolist())
    ie.makeInference()
    ref = np.array([ie.posterior(n).toarray() for n in FAP_NODES]) @ np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(FapSynthesizer(model).probabilities(p), ref, atol=1e-9, rtol=0)


def test_tempered_filter_step_equals_pyagrum_likelihood_raised(model, tmp_path, rng):
    """With the frames' evidence weight w the step is prior x P(e | Theta) ** w, P(e | Theta) from pyAgrum."""
    tempered = model.replace(frame_evidence_weight=0.35)
    bn = load_bn(tempered, tmp_path)  # the weight lives in the JSON; the BN is the same
    theta = rng.integers(0, 6, 6)
    levels = sample_levels(model, theta, rng).astype(int)
    levels[:, [MEASURE_KEYS.index("41"), MEASURE_KEYS.index("42")]] = -1
    f = ExpressionFilter(tempered)
    previous = f.posterior
    for lv in levels:
        mine = f.update_levels(lv)
        lik = posterior_theta(bn, np.full(6, 1 / 6), lv)  # proportional to P(e | Theta)
        ref = tempered.predict(previous) * lik ** 0.35
        np.testing.assert_allclose(mine, ref / ref.sum(), atol=1e-9, rtol=0)
        previous = mine


def test_generic_evidence_step_equals_pyagrum_on_the_generic_fap_nodes(model, tmp_path, rng):
    """FAPs measured against the generic face are evidence on the GFAP nodes of the same BIF:
    the filter's step equals pyAgrum's posterior with that evidence (the own FAP nodes unobserved)."""
    model = model.replace(evidence_weight=1.0, frame_evidence_weight=1.0)
    bn = load_bn(model, tmp_path)
    theta = rng.integers(0, 6, 10)
    levels = sample_levels(model, theta, rng).astype(int)
    levels[rng.random(levels.shape) < 0.3] = -1
    levels[:, [MEASURE_KEYS.index("41"), MEASURE_KEYS.index("42")]] = -1
    f = ExpressionFilter(model)
    previous = f.posterior
    differs = False
    for lv in levels:
        mine = f.update_levels(lv, evidence="generic")
        prior = model.predict(previous)
        ref = posterior_theta(bn, prior, lv, GENERIC_FAP_NODES)
        np.testing.assert_allclose(mine, ref, atol=1e-9, rtol=0)
        differs |= not np.allclose(ref, posterior_theta(bn, prior, lv), atol=1e-6)
        previous = mine
    assert differs  # the generic tables are their own, not a copy of the own ones


def test_generic_values_use_the_generic_cut_points(model):
    """A value between the two modes' cut points reads differently through each."""
    j = int(np.argmax(np.abs(model.generic_thresholds[:, 0] - model.thresholds[:, 0])))
    assert model.generic_thresholds[j, 0] != model.thresholds[j, 0]
    x = np.full(len(MEASURE_KEYS), np.nan)
    x[j] = (model.generic_thresholds[j, 0] + model.thresholds[j, 0]) / 2
    assert model.discretize_array(x, "generic")[j] != model.discretize_array(x)[j]
