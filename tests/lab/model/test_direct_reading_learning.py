"""lab.model.direct_reading and the weights fitted with it: learned on labelled photos, calm ones read near uniform."""

import numpy as np
import pytest

from lab.model.data import DataError, FapTable
from lab.model.direct_reading import learn_direct_reading, targets
from lab.model.evaluate import DIRECT_WEIGHTS, WEIGHTS, fit_product_weights
from protocol.facs import EXTRA_KEYS
from protocol.model.structure import MEASURE_KEYS
from protocol.vocabulary import EXPRESSIONS


def _photos(rng, people=("a", "b", "c"), per_person=12, calm=4):
    """Each expression a bump on one measured FAP of its own; calm photos at rest; FAP 41 never measured."""
    n_fap = len(MEASURE_KEYS)
    rows, labels, who = [], [], []
    for p in people:
        for i in range(per_person + calm):
            v = rng.normal(0, 3.0, n_fap)
            v[MEASURE_KEYS.index("41")] = np.nan
            if i < per_person:
                v[i % 6] += 40.0
            rows.append(v)
            labels.append(EXPRESSIONS[i % 6] if i < per_person else "neutral")
            who.append(p)
    return FapTable(np.array(rows), labels, who, [f"x{i}" for i in range(len(rows))])


def test_targets_are_the_soft_labels_normalised_and_the_uniform_for_calm_photos(rng):
    t = _photos(rng, people=("a",), per_person=6, calm=2)
    soft = np.zeros((len(t), 6))
    soft[:6] = 2 * np.eye(6) + 1.0  # unnormalised shares
    t = FapTable(t.values, t.labels[:-1] + [None], t.performers, t.sources, soft)  # the last row unlabelled
    rows, target = targets(t)
    assert rows.tolist() == [True] * 7 + [False]
    np.testing.assert_allclose(target.sum(axis=1), 1.0)
    np.testing.assert_allclose(target[0], (2 * np.eye(6)[0] + 1.0) / 8.0)
    np.testing.assert_allclose(target[6], np.full(6, 1 / 6))


def test_the_learned_reading_names_expressions_and_reads_calm_faces_near_uniform(rng):
    train, test = _photos(rng), _photos(rng, people=("d",))
    r = learn_direct_reading(train)
    assert "41" not in r.keys and len(r.keys) == len(MEASURE_KEYS) - 1
    p = np.exp(r.log_posteriors(test.values))
    theta = test.theta_index()
    assert np.mean(p[theta >= 0].argmax(axis=1) == theta[theta >= 0]) >= 11 / 12
    assert p[test.calm_mask()].max(axis=1).mean() < 0.5 < p[theta >= 0].max(axis=1).mean()


def test_the_reading_learns_from_the_extra_measures_where_the_photos_have_them(rng):
    """Happiness and sadness alike on every FAP, told apart by the inner lip alone (extra measure "8")."""
    def photos(people):
        t = _photos(rng, people)
        values, extras = t.values.copy(), np.full((len(t), len(EXTRA_KEYS)), np.nan)
        theta = t.theta_index()
        values[theta == 1] = values[theta == 0][: (theta == 1).sum()]  # sadness measures as happiness does
        extras[:, EXTRA_KEYS.index("8")] = rng.normal(0, 3.0, len(t)) + np.where(theta == 1, 40.0, 0.0)
        return FapTable(values, t.labels, t.performers, t.sources, extras=extras)

    train, test = photos(("a", "b", "c")), photos(("d",))
    r = learn_direct_reading(train)
    assert r.extras == ("8",)  # the measures the photos never give are left out
    theta, x = test.theta_index(), test.extra_columns()
    p = np.exp(r.log_posteriors(test.values, extras=x))
    told = np.isin(theta, (0, 1))
    assert np.mean(p[told].argmax(axis=1) == theta[told]) >= 0.9
    blind = learn_direct_reading(train, extras=False)
    assert blind.extras == ()
    assert np.mean(np.exp(blind.log_posteriors(test.values))[told].argmax(axis=1) == theta[told]) < 0.8


def _posteriors(rng, y, sure):
    p = rng.dirichlet(np.ones(6), len(y))
    if sure:
        p = 0.2 * p
        p[np.arange(len(y)), y] += 0.8
    return p


def test_the_exponent_follows_the_reading_that_knows(rng):
    y = rng.integers(0, 6, 200)
    calm = np.full((0, 6), 1 / 6)
    for bn_knows in (True, False):
        a, b, _ = fit_product_weights(y, _posteriors(rng, y, bn_knows), calm, _posteriors(rng, y, not bn_knows), calm)
        assert a in WEIGHTS and b in DIRECT_WEIGHTS
        assert (b == 0.0) if bn_knows else (b > 0.5 and a <= 0.1)


def _generic_photos(rng, people=("a", "b", "c", "d"), per_person=12, calm=6):
    """Against the generic face: each person's FAPs carry a resting offset of their own (so a calm
    face measures far from zero); an expression adds a bump to one FAP and raises one blendshape."""
    from analyzer.tracker import BLENDSHAPE_NAMES
    from lab.model.own_estimate import BLENDSHAPES

    base = _photos(rng, people, per_person, calm)
    offsets = {p: rng.normal(0, 25.0, len(MEASURE_KEYS)) for p in people}
    values = base.values + np.array([offsets[p] for p in base.performers])
    shapes = rng.uniform(0, 0.05, (len(base), len(BLENDSHAPE_NAMES)))
    expressive = base.theta_index() >= 0
    shapes[expressive, BLENDSHAPE_NAMES.index(BLENDSHAPES[0])] += 0.6
    return FapTable(values, base.labels, base.performers, base.sources, None, shapes)


def test_the_generic_reading_tells_calm_faces_from_expressions_where_the_faps_cannot(rng):
    from lab.model.direct_reading import learn_generic_direct_reading
    from lab.model.own_estimate import BLENDSHAPES

    train, test = _generic_photos(rng), _generic_photos(rng, people=("e",))
    rows, target = targets(train, calm_class=True)
    assert target.shape == (rows.sum(), 7) and np.all(target[train.calm_mask()[rows], 6] == 1.0)
    r = learn_generic_direct_reading(train)
    assert r.reads_calm and r.blendshapes == BLENDSHAPES
    shapes = test.blendshape_columns(BLENDSHAPES)
    c = r.calm_probability(test.values, shapes)
    assert c[test.calm_mask()].min() > 0.5 > c[test.theta_index() >= 0].max()
    no_shapes = FapTable(train.values, train.labels, train.performers, train.sources)
    with pytest.raises(DataError, match="blendshape"):
        learn_generic_direct_reading(no_shapes)
    assert r.extras == ()  # photos without extra measures: a reading without them
    extras = np.full((len(train), len(EXTRA_KEYS)), np.nan)
    extras[:, EXTRA_KEYS.index("4i")] = rng.normal(0, 3.0, len(train))
    measured = FapTable(train.values, train.labels, train.performers, train.sources, None, train.blendshapes, extras)
    assert learn_generic_direct_reading(measured).extras == ()  # the shipped recipe reads none of them
    with_extras = learn_generic_direct_reading(measured, extras=True)  # research (`lab.model.trials generic-extras`)
    assert with_extras.extras == ("4i",) and with_extras.blendshapes == BLENDSHAPES
    assert len(with_extras.mean) == len(r.mean) + 1  # FAPs, then the extra measure, then the scores


def test_the_analyzer_csv_s_extra_columns_are_read_and_a_csv_without_them_reads_none(tmp_path):
    import csv

    from analyzer.outputs import EXTRA_COLUMNS, FAP_COLUMNS
    from lab.model.data import read_fap_csv

    def write(path, columns, rows):
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["source", "success", "label", *columns])
            w.writerows(rows)

    write(tmp_path / "new.csv", FAP_COLUMNS + EXTRA_COLUMNS,
          [["a.jpg", 1, "happiness", *["1.0"] * len(FAP_COLUMNS), "7.5", *[""] * (len(EXTRA_COLUMNS) - 1)]])
    write(tmp_path / "old.csv", FAP_COLUMNS, [["b.jpg", 1, "sadness", *["2.0"] * len(FAP_COLUMNS)]])
    new = read_fap_csv([tmp_path / "new.csv"], label_column="label")
    assert new.extras[0, 0] == 7.5 and np.isnan(new.extras[0, 1:]).all()
    old = read_fap_csv([tmp_path / "old.csv"], label_column="label")
    assert old.extras is None and np.isnan(old.extra_columns()).all()
    both = read_fap_csv([tmp_path / "new.csv", tmp_path / "old.csv"], label_column="label")
    assert both.extras.shape == (2, len(EXTRA_KEYS)) and np.isnan(both.extras[1]).all()
