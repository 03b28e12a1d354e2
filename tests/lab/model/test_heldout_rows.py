"""The held-out rows: who is trained on what, and the regression baseline they are compared with."""

import numpy as np

from lab.model.baseline import fit_predict
from lab.model.data import FapTable
from lab.model.datasets import LabelledTable
from lab.model.heldout import plan, row_name, run_plan
from protocol.vocabulary import EXPRESSIONS


def _table(rng, people, per_person=6, shift=0.0, name="x"):
    """Six classes, each a bump on its own column (plus noise and one never-measured column)."""
    labels = [EXPRESSIONS[i % 6] for i in range(per_person)]
    rows, who = [], []
    for p in people:
        for i in range(per_person):
            v = rng.normal(0, 0.3, 8) + shift
            v[i % 6] += 3.0
            v[7] = np.nan
            rows.append(v)
            who.append(p)
    return FapTable(np.array(rows), labels * len(people), who, [f"{name}{i}" for i in range(len(rows))])


def test_the_regression_separates_separable_classes_and_ignores_a_never_measured_column():
    rng = np.random.default_rng(0)
    train, test = _table(rng, ["a", "b", "c"]), _table(rng, ["d"])
    test.values[0, 0] = np.nan  # a missing cell reads as the training mean, not as a crash
    y, yhat = fit_predict(train, test)
    assert len(y) == 6 and np.mean(y == yhat) >= 5 / 6


def test_the_shipped_generic_rows_learn_own_nodes_on_own_photos_and_generic_nodes_on_generic_photos(monkeypatch):
    rng = np.random.default_rng(1)
    tables = {(s, m): LabelledTable(s, m, _table(rng, [f"{s}1", f"{s}2"], name=f"{s}-{m}-"))
              for s in ("tcce", "ckplus", "yale") for m in ("own", "generic")}
    seen, read = [], []

    class Model:
        def direct_reading_for(self, evidence):
            return None  # the BN alone

        def replace(self, **_):
            return self

    def who(tables_):
        return [(src[:src.rindex("-")], p) for t in tables_ for src, p in zip(t.sources, t.performers)]

    def fit(own, generic):
        seen.append((who(own), who(generic)))
        return Model()

    def posteriors(model, table, evidence):
        read.append((table.sources[0][:table.sources[0].rindex("-")], evidence))
        return np.full((len(table), 6), 1 / 6)

    monkeypatch.setattr("lab.model.heldout.still_posteriors", posteriors)
    name = "tcce (generic neutral), LOSO, trained on tcce+ckplus+yale (own+generic)"
    row = [r for r in plan() if row_name(*r) == name]
    assert len(row) == 1
    run_plan(row, lambda s, m: tables[(s, m)], fit)
    assert len(seen) == 2  # one model per tcce person, learned without that person
    for held_out, (own, generic) in zip(("tcce1", "tcce2"), seen):
        assert {m for m, _ in own} == {"tcce-own", "ckplus-own", "yale-own"}
        assert {m for m, _ in generic} == {"tcce-generic", "ckplus-generic", "yale-generic"}
        for rows, m in ((own, "tcce-own"), (generic, "tcce-generic")):
            assert {p for src, p in rows if src == m} == {"tcce1", "tcce2"} - {held_out}
    assert read == [("tcce-generic", "generic")] * 2  # the held-out stills are read by the generic nodes
    # the references: the same stills read by own nodes learned on own photos, or on generic ones
    assert {(r[2], r[3]) for r in plan() if r[1] == "generic" and r[0] == "loso"} >= {("own", "tcce"), ("generic", "tcce")}


def test_the_regression_reference_follows_what_the_row_reads():
    from lab.model.baseline import regression_row

    loaded = []
    def load(name, mode):
        loaded.append((name, mode))
        return FapTable(np.zeros((6, 2)) + np.arange(6)[:, None], list(EXPRESSIONS), [f"p{i % 2}" for i in range(6)],
                        [""] * 6)
    by_name = {row_name(*r): r for r in plan()}
    shipped = by_name["tcce (generic neutral), LOSO, trained on tcce+ckplus+yale (own+generic)"]
    assert regression_row(shipped, load) is not None and set(loaded) == {(n, "generic") for n in ("tcce", "ckplus", "yale")}
    reference = by_name["tcce (generic neutral), LOSO, trained on tcce+ckplus+yale (own)"]
    assert regression_row(reference, load) is None
    assert regression_row(by_name["tcce (own neutral), LOSO, trained on tcce+ckplus+yale"], load) is not None


def test_the_wild_set_is_scored_with_the_generic_neutral_by_a_model_of_the_three_sets(tmp_path):
    from lab.model.datasets import wild_photos
    from lab.model.heldout import SETS

    folder = tmp_path / "wild_stills"
    folder.mkdir()
    (folder / "labels.tsv").write_text("path\tlabel\n" "images/Colin_Powell_0030.jpg\tanger\n"
                                       "images/Colin_Powell_0031.jpg\tneutral\n" "images/Ann_Lee_0002.jpg\tcontempt\n")
    photos = wild_photos(tmp_path).photos
    assert [(p.label, p.subject, p.neutrals) for p in photos] == [("anger", "Colin_Powell", ()), ("neutral", "Colin_Powell", ())]
    rows = [r for r in plan() if r[3] == "wild"]
    assert rows == [("cross", "generic", "own+generic", "wild", SETS)]


def test_each_person_is_tempered_by_the_others_untempered_probabilities_in_any_order():
    from lab.model.evaluate import fit_evidence_weight, log_tempered
    from lab.model.heldout import Scores, tempered_per_person
    rng = np.random.default_rng(3)
    people = np.repeat(["a", "b", "c", "d"], 50)
    p = rng.dirichlet(np.ones(6) * 0.4, size=len(people))
    y = p.argmax(axis=1)
    y[::3] = rng.integers(0, 6, len(y[::3]))  # overconfident: a third of the labels disagree
    calm = rng.dirichlet(np.ones(6) * 0.4, size=8)
    calm_who = np.repeat(["a", "b", "c", "d"], 2)
    forward = tempered_per_person(Scores("x", y, p.copy(), calm.copy()), ["a", "b", "c", "d"], people, calm_who)
    backward = tempered_per_person(Scores("x", y, p.copy(), calm.copy()), ["d", "c", "b", "a"], people, calm_who)
    assert np.allclose(forward.p, backward.p) and np.allclose(forward.calm, backward.calm)
    w = fit_evidence_weight(y[people != "a"], p[people != "a"], calm[calm_who != "a"])[0]
    assert w < 1.0
    assert np.allclose(forward.p[people == "a"], np.exp(log_tempered(p[people == "a"], w)))
    assert np.allclose(forward.calm[calm_who == "a"], np.exp(log_tempered(calm[calm_who == "a"], w)))
