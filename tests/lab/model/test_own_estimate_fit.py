"""Learning the generic stills' own-neutral estimate (`lab.model.own_estimate`)."""

import numpy as np

from analyzer.tracker import BLENDSHAPE_NAMES
from lab.model.data import FapTable
from lab.model.own_estimate import BLENDSHAPES, fit_own_estimate, learn_own_estimate, paired
from protocol.model.structure import MEASURE_KEYS


def _tables(rng, n=300):
    """Generic FAPs = own FAPs + a resting offset the blendshapes do not see; own FAPs a linear
    function of the blendshapes.  The tables list the photos in different orders."""
    shapes = np.full((n, len(BLENDSHAPE_NAMES)), np.nan)
    used = [BLENDSHAPE_NAMES.index(b) for b in BLENDSHAPES]
    shapes[:, used] = rng.uniform(0, 1, (n, len(used)))
    mix = rng.normal(0, 40, (len(used), len(MEASURE_KEYS)))
    own = shapes[:, used] @ mix
    generic = own + rng.normal(0, 20, (n, len(MEASURE_KEYS)))
    people, sources = [f"p{i % 7}" for i in range(n)], [f"img{i}.png" for i in range(n)]
    order = rng.permutation(n)
    own_t = FapTable(own[order], [None] * n, [people[i] for i in order], [sources[i] for i in order])
    gen_t = FapTable(generic, [None] * n, people, sources, blendshapes=shapes)
    return own_t, gen_t, own, generic, shapes[:, used]


def test_photos_are_paired_by_person_and_file_not_by_row(rng):
    own_t, gen_t, own, generic, shapes = _tables(rng)
    g, s, o = paired(own_t, gen_t)
    np.testing.assert_array_equal(o, own)
    np.testing.assert_array_equal(g, generic)
    np.testing.assert_array_equal(s, shapes)


def test_the_learned_map_recovers_the_own_faps_better_than_the_generic_ones(rng):
    own_t, gen_t, own, generic, shapes = _tables(rng)
    est = learn_own_estimate(own_t, gen_t, strength=1.0)
    assert est.blendshapes == BLENDSHAPES
    err = np.abs(est.estimate(generic, shapes) - own)
    assert err.mean() < 0.25 * np.abs(generic - own).mean()
    # the error the reading assumes is the residual spread on the photos it was learned on
    np.testing.assert_allclose(est.error_sd, np.maximum(np.sqrt((err ** 2).mean(0)), 1.0), rtol=1e-5)


def test_no_blendshapes_no_map(rng):
    own_t, gen_t, *_ = _tables(rng)
    gen_t.blendshapes = None
    assert learn_own_estimate(own_t, gen_t) is None


def test_an_unobserved_input_counts_as_its_mean(rng):
    x = rng.normal(0, 1, (50, len(MEASURE_KEYS)))
    s = rng.uniform(0, 1, (50, 2))
    x[::5, 0] = np.nan
    est = fit_own_estimate(x, s, x * 2.0, ("jawOpen", "mouthPucker"), 1.0)
    assert np.isfinite(est.weights).all() and np.isfinite(est.mean).all()
