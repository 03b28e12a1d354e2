"""lab.model.baseline's held-out regression, the one the screenings share: each person scored by a fit on the others."""

import numpy as np

from lab.model.baseline import loso_accuracy, predicted


def _people(rng, n_people=4, per_person=18, shift=0.0):
    """Each expression a bump on its own column; ``shift`` moves one person's rows (a resting shape)."""
    x, y, who = [], [], []
    for p in range(n_people):
        for i in range(per_person):
            v = rng.normal(0, 0.3, 6)
            v[i % 6] += 2.0
            x.append(v + (shift if p == 0 else 0.0))
            y.append(i % 6)
            who.append(f"p{p}")
    return np.array(x), np.array(y), np.array(who)


def test_what_separates_the_others_scores_a_held_out_person():
    x, y, who = _people(np.random.default_rng(3))
    assert loso_accuracy(x, y, who) > 0.95
    shuffled = np.random.default_rng(4).permutation(y)
    assert loso_accuracy(x, shuffled, who) < 0.45  # nothing to learn across people: about chance


def test_the_held_out_person_is_never_in_the_fit():
    # person p0's rows carry their labels in columns nobody else has: a fit that saw p0 would read them
    x, y, who = _people(np.random.default_rng(5))
    x = np.hstack([x, np.eye(6)[y] * (who == "p0")[:, None]])
    x[who == "p0", :6] = np.random.default_rng(6).normal(0, 0.3, (np.sum(who == "p0"), 6))
    assert predicted(x, y, x[who == "p0"]).tolist() == y[who == "p0"].tolist()  # in-sample it reads it
    held = who == "p0"
    assert np.mean(predicted(x[~held], y[~held], x[held]) == y[held]) < 0.5
    assert loso_accuracy(x, y, who) < 0.9


def test_a_column_constant_in_training_is_dropped_not_divided_by_zero():
    x, y, who = _people(np.random.default_rng(7))
    x = np.hstack([x, np.where(who == "p0", 50.0, 1.0)[:, None]])  # constant on everyone but p0
    held = who == "p0"
    assert np.mean(predicted(x[~held], y[~held], x[held]) == y[held]) > 0.9
