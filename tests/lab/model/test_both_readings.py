"""lab.model.both_readings: the two readings' combination and its held-out weights, on posteriors whose answer is known."""

import itertools

import numpy as np

from lab.model.both_readings import WEIGHTS, combined, held_out_combination, log_score


def readings(informative: str, n_people=4, per_person=30, seed=0):
    """Expression photos whose label one reading names (with noise), the other reading random."""
    rng = np.random.default_rng(seed)
    n = n_people * per_person
    y = rng.integers(0, 6, n)
    good = np.log(np.full((n, 6), 0.1 / 5))
    good[np.arange(n), y] = np.log(0.9)
    noise = np.log(rng.dirichlet(np.ones(6), n))
    r = {"y": y, "who": np.repeat([f"p{i}" for i in range(n_people)], per_person)}
    r["first"], r["second"] = (good, noise) if informative == "first" else (noise, good)
    return r


def test_combined_is_a_normalised_weighted_product():
    r = readings("first")
    sel = np.ones(len(r["y"]), bool)
    lp = combined(r, 0.5, 0.25, sel)
    np.testing.assert_allclose(np.exp(lp).sum(axis=1), 1.0)
    want = np.exp(0.5 * r["first"] + 0.25 * r["second"])
    np.testing.assert_allclose(np.exp(lp), want / want.sum(axis=1, keepdims=True))


def test_the_held_out_weights_follow_the_reading_that_knows():
    grid = [ab for ab in itertools.product(WEIGHTS, WEIGHTS) if ab != (0.0, 0.0)]
    for informative in ("first", "second"):
        r = readings(informative)
        logp, chosen = held_out_combination(r, grid)
        assert (logp.argmax(axis=1) == r["y"]).mean() == 1.0
        a, b = zip(*chosen)
        assert (min(a) > max(b)) if informative == "first" else (min(b) > max(a))


def test_calm_photos_score_against_the_uniform():
    r = readings("first")
    r["y"] = np.full(len(r["y"]), -1)  # all calm: the best weights are the ones that flatten P most
    sel = np.ones(len(r["y"]), bool)
    assert log_score(r, 0.05, 0.0, sel) > log_score(r, 1.0, 0.0, sel)


def test_aligned_pairs_each_photo_with_its_generic_row():
    from lab.model.both_readings import aligned
    from lab.model.data import FapTable

    def table(sources, labels, offset):
        n = len(sources)
        return FapTable(np.arange(n, dtype=float)[:, None] + offset, labels, ["p"] * n, sources)

    own = table(["d/a.jpg", "d/b.jpg", "d/c.jpg", "d/x.jpg"], ["happiness", "neutral", None, "anger"], 0.0)
    generic = table(["g/x.jpg", "g/b.jpg", "g/a.jpg"], ["anger", "neutral", "happiness"], 100.0)
    o, g = aligned(own, generic)
    # c has no label (dropped), every kept photo has its generic row in the same position
    assert [s.split("/")[1] for s in o.sources] == ["a.jpg", "b.jpg", "x.jpg"]
    assert [s.split("/")[1] for s in g.sources] == ["a.jpg", "b.jpg", "x.jpg"]
    assert g.values[:, 0].tolist() == [102.0, 101.0, 100.0] and g.labels == o.labels
