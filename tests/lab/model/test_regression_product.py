"""lab.model.regression_product: the regression's targets and reading, and the held-out loop both research readings share."""

import numpy as np

from lab.model.baseline import softmax_regression, standardised
from lab.model.both_readings import held_out
from lab.model.data import FapTable
from lab.model.direct_reading import generic_inputs
from lab.model.regression_product import regression_posteriors
from protocol.vocabulary import EXPRESSIONS


def _table(rng, people=("a", "b", "c"), per_person=12, calm=4, soft=None):
    """Each expression a bump on its own column; calm photos at rest."""
    rows, labels, who = [], [], []
    for p in people:
        for i in range(per_person):
            v = rng.normal(0, 0.3, 7)
            v[i % 6] += 3.0
            rows.append(v)
            labels.append(EXPRESSIONS[i % 6])
            who.append(p)
        for _ in range(calm):
            rows.append(rng.normal(0, 0.3, 7))
            labels.append("neutral")
            who.append(p)
    n = len(rows)
    return FapTable(np.array(rows), labels, who, [f"x{i}" for i in range(n)], soft)


def test_soft_one_hot_targets_fit_the_same_regression_as_labels():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(40, 3)), rng.integers(0, 6, 40)
    np.testing.assert_allclose(softmax_regression(x, y, 0.1), softmax_regression(x, np.eye(6)[y], 0.1), atol=1e-6)


def test_a_row_of_weight_two_fits_as_that_row_twice():
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(30, 3)), rng.integers(0, 6, 30)
    weights = np.where(np.arange(30) < 10, 2.0, 1.0)
    doubled = softmax_regression(np.vstack([x, x[:10]]), np.concatenate([y, y[:10]]), 0.1)
    np.testing.assert_allclose(softmax_regression(x, y, 0.1, weights), doubled, atol=1e-5)
    assert not np.allclose(softmax_regression(x, y, 0.1), doubled, atol=1e-3)


def test_standardised_uses_the_training_columns_and_drops_never_measured_ones():
    x = np.array([[1.0, np.nan, 2.0], [3.0, np.nan, np.nan]])
    z, zt = standardised(x, np.array([[2.0, 5.0, np.nan]]))
    assert z.shape == (2, 2) and zt.shape == (1, 3)  # the NaN column dropped, a bias column on the test rows
    np.testing.assert_allclose(z[:, 0], [-1.0, 1.0])
    np.testing.assert_allclose(zt[0], [0.0, 0.0, 1.0])  # the training mean, and a missing cell read as it


def test_the_regression_names_expressions_and_reads_a_calm_face_as_near_uniform():
    rng = np.random.default_rng(2)
    train, test = _table(rng), _table(rng, people=("d",))
    p = regression_posteriors(train, test, "own")
    theta = test.theta_index()
    assert np.mean(p[theta >= 0].argmax(axis=1) == theta[theta >= 0]) >= 11 / 12
    assert p[test.calm_mask()].max(axis=1).mean() < 0.5 < p[theta >= 0].max(axis=1).mean()


def test_generic_stills_add_the_blendshapes_to_the_fap_columns():
    rng = np.random.default_rng(3)
    t = _table(rng, people=("a",), per_person=6, calm=0)
    assert t.values.shape == (6, 7)  # the own reading's inputs: the FAPs
    assert generic_inputs(t).shape[1] > 7  # the generic reading's (and the research product's): FAPs + scores


def test_each_person_is_read_by_what_was_learned_without_them():
    rng = np.random.default_rng(4)
    t = _table(rng)
    people = np.array(t.performers)
    learned_without = []

    def fit_for(person):
        learned_without.append(person)
        return person

    def read(learned, sel):
        assert set(people[sel]) == {learned}  # the rows of exactly the person left out
        return np.full((sel.sum(), 6), 1 / 6)

    r = held_out(t, fit_for, {"first": read})
    assert learned_without == ["a", "b", "c"]
    np.testing.assert_allclose(r["first"], np.log(1 / 6))
    assert r["who"].tolist() == t.performers and (r["y"] == t.theta_index()).all()
