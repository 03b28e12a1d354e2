"""Accuracy on real faces, per dataset: the held-out rows of issue 10.

Every number in the main tables is held out (`lab.model.heldout`, the rows of
`python -m lab.model.evaluate --all`): a model is learned with the shipped recipe on photos of
*other* people (in-dataset, leave-one-subject-out) or of other sets (cross-dataset) and scored
on the rest as stills, against the observers' majority (tcce) or the set's label.  Photos are
measured against the person's calm photo ("own") or the generic face ("generic").  The shipped
model was learned on all three sets, so scoring it on them is in-sample: that is one separate
table, labelled so, as an upper reference only.  The rows are stored (`heldout_rows`): computing
them takes many minutes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lab.evaluation import plots
from lab.evaluation.context import Context, Unavailable
from lab.evaluation.heldout_rows import MODEL_CACHE, REGENERATE, Row, held_out_rows
from lab.evaluation.report import Section
from lab.shared_data import ABSENT, shared_data_root
from protocol.vocabulary import EXPRESSIONS

TITLE = "5. Accuracy on real faces, held out: per dataset (issue 10)"
# issue 10's "What must hold" (top-1 against observer_max_label; calm photos' mean largest P)
TARGETS = {("loso", "own", "own", "tcce"): ">= 0.70", ("loso", "generic", "own+generic", "tcce"): ">= 0.65",
           ("loso", "own", "own", "ckplus"): ">= 0.85"}
CALM_TARGET = 0.35
SET_NAMES = {"tcce": "tcce_dev", "ckplus": "CK+ (ckplus_dev)", "yale": "yalefaces", "wild": "wild_stills"}


# what a generic row's FAP nodes learned on (`lab.model.heldout.TRAIN_MODES`)
_GENERIC_TRAINING = {"own+generic": "generic FAP nodes", "own": "own FAP nodes only", "generic": "generic-measured"}


def _trained(r: Row) -> str:
    plain = r.train_mode == r.test_mode == "own"
    return "+".join(r.train) + ("" if plain else f" ({_GENERIC_TRAINING.get(r.train_mode, r.train_mode)})")


def _calm(r: Row) -> str:
    return f"{r.scores.calm_max:.3f} ({len(r.scores.calm)})" if len(r.scores.calm) else "-"


def _table_rows(rows: list[Row]) -> list[list]:
    return [[SET_NAMES[r.test], r.test_mode, _trained(r), len(r.scores.y), r.scores.accuracy, r.regression,
             _calm(r), TARGETS.get((r.kind, r.test_mode, r.train_mode, r.test), "reported")] for r in rows]


HEADER = ["test set", "neutral", "trained on", "n", "top-1", "logistic regression, same row",
          f"calm photos: mean largest P (n; target <= {CALM_TARGET})", "issue 10 target"]


def _confusions(s: Section, ctx: Context, rows: list[Row]) -> None:
    for i, r in enumerate(rows):
        held = "leave-one-subject-out" if r.in_dataset else "cross-dataset"
        title = f"{SET_NAMES[r.test]} ({r.test_mode} neutral), {held}, trained on {_trained(r)}"
        s.figure(f"Confusion matrix, held out: {title}; top-1 {r.scores.accuracy:.3f} of {len(r.scores.y)} "
                 "(rows: label, counts, colour = row share).",
                 plots.confusion(ctx.figures / f"heldout_confusion_{i:02d}.png", r.scores.confusion(),
                                 EXPRESSIONS, title))


def _recall_table(s: Section, rows: list[Row]) -> None:
    """Per expression, the held-out recall of each row (a row's confusion matrix, in one line)."""
    header = ["row", *EXPRESSIONS]
    out = []
    for r in rows:
        m = r.scores.confusion()
        out.append([f"{r.test} ({r.test_mode}), {'LOSO' if r.in_dataset else 'cross'}, {_trained(r)}",
                    *[(m[i, i] / m[i].sum()) if m[i].sum() else "-" for i in range(6)]])
    s.text("Recall per expression (the diagonal of each row's confusion matrix; '-' = the set has none):")
    s.table(header, out)


def _in_sample(s: Section, ctx: Context, root: Path) -> None:
    """The shipped model on the same photos it was learned from: labelled in-sample."""
    from lab.model.datasets import load_set
    from lab.model.heldout import SETS, still_posteriors

    model = ctx.model()
    notes = " ".join(str(v) for v in (getattr(model, "provenance", {}) or {}).values())
    rows = []
    for name in SETS:
        table = load_set(name, "own", MODEL_CACHE, root).table
        p, theta = still_posteriors(model, table), table.theta_index()
        calm = p[table.calm_mask()]
        seen = name in notes
        rows.append([f"{SET_NAMES[name]} (own neutral)",
                     "IN-SAMPLE: the shipped model was learned on these photos" if seen else "not in its training data",
                     int((theta >= 0).sum()), float(np.mean(p[theta >= 0].argmax(axis=1) == theta[theta >= 0])),
                     f"{calm.max(axis=1).mean():.3f} ({len(calm)})" if len(calm) else "-"])
    s.text("The shipped model (`protocol/model/`) on the same photos, as stills.  Where it was learned on them "
           "this is in-sample, an upper reference only, never a held-out figure:")
    s.table(["photos", "in-sample?", "n", "top-1", "calm photos: mean largest P (n)"], rows)


def accuracy(ctx: Context) -> Section:
    s = Section(TITLE)
    root = shared_data_root()
    if root is None:
        raise Unavailable(ABSENT)
    rows, folder = held_out_rows(root, ctx.cache)
    s.text("Every figure in the next two tables is held out (`lab.model.heldout`): the model is learned with the "
           "shipped recipe (EM from the expert prior, the generic FAP nodes then refined for the labels' "
           "conditional likelihood) on other people, and scored on each photo as a still "
           "(chance 1/6 = 0.167); tcce_dev against the observers' majority label.  'own' = measured against the "
           "person's calm photo, 'generic' = against the generic face (the shipped model reads those with its "
           "generic FAP nodes and, from the landmarker's blendshapes, with its own nodes on the FAPs estimated "
           "against the person's calm face, `lab.model.own_estimate`; the 'own FAP nodes only' row is what shipped before them, the 'generic-measured' "
           "row a model learned wholly on that measurement).  The logistic regression "
           "(`python -m lab.model.baseline`) is the issue's reference on the same rows (fitted on photos "
           "measured as the row's are; none for the two reference rows).")
    s.text("", "**In-dataset, held out (leave-one-subject-out; the model also learns from the other sets whole):**")
    s.table(HEADER, _table_rows([r for r in rows if r.in_dataset]))
    s.text("**Cross-dataset (learned on whole sets, tested on a set none of whose people it saw):**")
    s.table(HEADER, _table_rows([r for r in rows if not r.in_dataset]))
    s.text("Notes: " + "; ".join(f"{r.scores.name}: {', '.join(r.scores.notes)}" for r in rows if r.in_dataset))
    _recall_table(s, rows)
    _in_sample(s, ctx, root)
    s.text(f"Stored rows: `{_rel(folder)}` (recomputed when the analyzer's CSVs, `lab/model/` or `protocol/model/` "
           "change). Regenerate: delete that folder and run `python -m lab.evaluation --only 5.`; the same rows, "
           f"with their confusion matrices as text, from `{REGENERATE}` (it shares the analyzer's CSVs in "
           f"`{_rel(MODEL_CACHE)}`).")
    _confusions(s, ctx, rows)
    return s


def _rel(path: Path) -> str:
    from protocol.asset_dir import PROJECT_ROOT

    path = path.resolve()
    return path.relative_to(PROJECT_ROOT).as_posix() if path.is_relative_to(PROJECT_ROOT) else str(path)
