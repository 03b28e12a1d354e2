"""Section 5: the held-out rows are stored and reused, and the report keeps held-out and in-sample apart."""

from pathlib import Path

import numpy as np
import pytest

import lab.evaluation.accuracy as accuracy
import lab.evaluation.heldout_rows as heldout_rows
from lab.evaluation.context import Context
from lab.model.data import FapTable
from lab.model.datasets import LabelledTable
from lab.model.heldout import Scores, plan, row_name

ROWS = [r for r in plan() if r[1] == "own"][:1] + [r for r in plan() if r[0] == "cross"][:1] \
    + [r for r in plan() if r[1] == "generic" and r[2] == "own"][:1]  # a reference row: read by the own nodes


def _table(n_people=2):
    labels = ["happiness", "sadness", "neutral"] * n_people
    who = [f"p{i // 3}" for i in range(len(labels))]
    return FapTable(np.zeros((len(labels), 3)), labels, who, [f"x{i}.png" for i in range(len(labels))])


@pytest.fixture
def fake(monkeypatch, tmp_path):
    """plan() cut to three rows, the analyzer and the EM fits replaced by counters."""
    calls = {"rows": [], "key": "k1"}
    monkeypatch.setattr(heldout_rows, "plan", lambda: ROWS)
    monkeypatch.setattr(heldout_rows, "rows_key", lambda root, cache=None: calls["key"])
    monkeypatch.setattr(heldout_rows, "load_set", lambda name, mode, cache, root: LabelledTable(name, mode, _table()))
    monkeypatch.setattr("lab.model.baseline.score_row", lambda kind, test, others: 0.5)

    def run_plan(rows, load, fit):
        calls["rows"].append(row_name(*rows[0]))
        y = np.array([0, 1, 1])
        p = np.eye(6)[[0, 1, 0]] * 0.9 + 0.1 / 6  # two of three right
        return [Scores(row_name(*rows[0]), y, p, np.full((2, 6), 1 / 6), ["a note"])]

    monkeypatch.setattr(heldout_rows, "run_plan", run_plan)
    return calls, tmp_path


def test_rows_are_computed_once_then_read_back_identically(fake):
    calls, store = fake
    first, folder = heldout_rows.held_out_rows(Path("/data"), store)
    assert len(calls["rows"]) == 3 and folder.name == "heldout-k1"
    again, _ = heldout_rows.held_out_rows(Path("/data"), store)
    assert len(calls["rows"]) == 3  # nothing refitted
    for a, b in zip(first, again):
        assert a.scores.name == b.scores.name and a.scores.notes == ["a note"]
        assert np.array_equal(a.scores.p, b.scores.p) and a.scores.accuracy == pytest.approx(2 / 3)
    # the regression is the shipped rows' reference, none for a reference row
    assert [np.isnan(r.regression) for r in first] == [False, False, True]


def test_a_new_key_recomputes_and_removes_the_old_rows(fake):
    calls, store = fake
    heldout_rows.held_out_rows(Path("/data"), store)
    calls["key"] = "k2"
    heldout_rows.held_out_rows(Path("/data"), store)
    assert len(calls["rows"]) == 6
    assert [p.name for p in store.iterdir()] == ["heldout-k2"]


def test_a_row_killed_half_way_is_recomputed_not_read(fake):
    calls, store = fake
    _, folder = heldout_rows.held_out_rows(Path("/data"), store)
    victim = sorted(folder.glob("*.npz"))[0]
    victim.unlink()
    heldout_rows.held_out_rows(Path("/data"), store)
    assert len(calls["rows"]) == 4


def test_section_separates_held_out_from_in_sample(fake, monkeypatch):
    calls, store = fake

    class Model:
        provenance = {"cpt": "EM on the photo sets tcce, ckplus (own neutral)"}

    monkeypatch.setattr(accuracy, "shared_data_root", lambda: Path("/data"))
    monkeypatch.setattr("lab.model.datasets.load_set", lambda name, mode, cache, root: LabelledTable(name, mode, _table()))
    monkeypatch.setattr("lab.model.heldout.still_posteriors", lambda model, table: np.eye(6)[[0, 0, 0] * 2])
    ctx = Context(store / "exp")
    monkeypatch.setattr(Context, "model", lambda self: Model())
    monkeypatch.setattr(accuracy.plots, "confusion", lambda path, *a: path)
    lines = accuracy.accuracy(ctx).lines
    held = lines[:lines.index(next(x for x in lines if x.startswith("The shipped model")))]
    assert not any("IN-SAMPLE" in x for x in held)
    tables = [x for x in held if x.startswith("| tcce_dev") or x.startswith("| CK+")]
    assert len(tables) == 3 and all("| 0.667 |" in x for x in tables)  # the stored top-1, each row once
    cross = held.index(next(x for x in held if x.startswith("**Cross-dataset")))
    assert "cross-set" in row_name(*ROWS[1]) and any("CK+" in x for x in held[cross:cross + 5])
    in_sample = {x.split("|")[1].strip(): x for x in lines if x.startswith("| ") and "(own neutral) |" in x}
    assert "IN-SAMPLE" in in_sample["tcce_dev (own neutral)"] and "IN-SAMPLE" in in_sample["CK+ (ckplus_dev) (own neutral)"]
    assert "not in its training data" in in_sample["yalefaces (own neutral)"]
