"""Accuracy on real faces: tcce_dev photos, each against its own performer's neutral photos.

Runs the shipped analyzer on the photo folder (``--stills``: every photo its own session,
the DBN starting from its prior; ``--neutral-from-labels labels_all.tsv``: FAPUs and FAP
zero points from the same performer's calm photos, so the model is person-independent -
nothing is fitted to these performers here).  Top-1 accuracy against the posed label and
against the observers' majority, on all photos and on the 141 curated ones, a confusion
matrix, and the distribution on the neutral photos (how close to uniform).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from lab.evaluation import plots
from lab.evaluation.clips import ClipUnavailable, _file_hash, run_analyzer_to_csv
from lab.evaluation.context import Context, Unavailable
from lab.evaluation.report import Section
from lab.shared_data import shared_data_root
from protocol.vocabulary import EXPRESSIONS

TIMEOUT_S = 900


def _analyse_photos(ctx: Context, folder: Path, labels: Path) -> Path:
    ctx.cache.mkdir(parents=True, exist_ok=True)
    cached = ctx.cache / f"tcce-{_file_hash(labels)}-{ctx.version}.csv"
    if cached.is_file():
        return cached
    try:
        run_analyzer_to_csv([str(folder / "images"), "--stills", "--neutral-from-labels", str(labels)],
                            cached, "tcce_dev", TIMEOUT_S)
    except ClipUnavailable as exc:
        raise Unavailable(str(exc)) from None
    for stale in ctx.cache.glob("tcce-*"):  # older code versions
        if stale != cached:
            stale.unlink(missing_ok=True)
    return cached


def _read(path: Path) -> dict[str, np.ndarray]:
    """Photo file name -> (6,) probabilities (photos without a face or probabilities left out)."""
    out = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            try:
                p = np.array([float(row[f"p_{e}"]) for e in EXPRESSIONS])
            except (KeyError, ValueError):
                continue
            if np.isfinite(p).all() and row.get("success", "1").strip() in {"1", "true", "True"}:
                out[Path(row.get("source", "")).name] = p
    return out


def _model_saw(model, needle: str) -> bool:
    """Whether the committed model's provenance says it was learned on `needle` (e.g. tcce)."""
    notes = getattr(model, "provenance", {}) or {}
    return any(needle in str(v) for v in notes.values())


def _held_out(csv_path: Path, labels_path: Path):
    """lab.model.evaluate's leave-one-performer-out run, and its no-learning run of the expert
    prior; each (labels, predictions) or the reason it could not run."""
    try:
        from lab.model.evaluate import leave_one_performer_out
        from lab.model.learn import load_table
        from lab.model.prior import expert_model
    except ImportError as exc:
        return f"lab.model.evaluate not importable ({exc})", None
    data = load_table([str(csv_path)], str(labels_path), None)
    runs = []
    for learn_model in (True, False):
        try:
            y, yhat, _ = leave_one_performer_out(data, expert_model(), learn_model=learn_model)
            runs.append((np.asarray(y), np.asarray(yhat)))
        except Exception as exc:  # a data problem in one run: report it, keep the other
            runs.append(f"{type(exc).__name__}: {exc}")
    return runs[0], runs[1]


def _cached_held_out(csv_path: Path, labels_path: Path):
    """`_held_out`, cached next to the analyzer CSV it was computed from (the EM folds take a minute)."""
    store = csv_path.with_suffix(".lopo.npz")
    if store.is_file():
        with np.load(store) as z:
            return (z["y0"], z["p0"]), (z["y1"], z["p1"])
    lopo, prior = _held_out(csv_path, labels_path)
    if not isinstance(lopo, str) and not isinstance(prior, str):
        np.savez(store, y0=lopo[0], p0=lopo[1], y1=prior[0], p1=prior[1])
    return lopo, prior


def accuracy(ctx: Context) -> Section:
    s = Section("5. Accuracy on real faces (tcce_dev)")
    root = shared_data_root()
    folder = root / "tcce_dev" if root else None
    if folder is None or not (folder / "labels_all.tsv").is_file():
        raise Unavailable("../shared/data/tcce_dev/labels_all.tsv is absent")
    labels_path = folder / "labels_all.tsv"
    with open(labels_path, newline="") as f:
        labels = {Path(r["path"]).name: r for r in csv.DictReader(f, delimiter="\t")}
    csv_path = _analyse_photos(ctx, folder, labels_path)
    probs = _read(csv_path)
    model = ctx.model()
    in_sample = _model_saw(model, "tcce") or _model_saw(model, "labels_all")
    n_expr = sum(1 for r in labels.values() if r["posed_label"] in EXPRESSIONS)

    # 1. held out: leave-one-performer-out (the model helper's evaluator, reused as is)
    lopo, prior = _cached_held_out(csv_path, labels_path)
    rows = _held_out_rows(lopo, prior)
    # 2. the shipped path: the analyzer's own probabilities with the committed model
    conf = _committed_confusion(labels, probs)
    shipped = "committed model through the analyzer CLI" + (
        " — IN-SAMPLE: this model was learned on these photos" if in_sample else "")
    rows.append([shipped, int(conf.sum()), np.trace(conf) / conf.sum() if conf.sum() else float("nan")])
    s.text(f"{n_expr} expression photos (posed label = truth; chance 1/6 = 0.167), each measured by the analyzer "
           "against its own performer's calm photos (`--stills --neutral-from-labels labels_all.tsv`).")
    s.table(["model", "n", "top-1 accuracy"], rows)
    if not isinstance(lopo, str):
        from lab.model.evaluate import confusion as confusion_matrix

        held = confusion_matrix(*lopo)
        per_class = [[e, int(held[i].sum()), held[i, i] / held[i].sum() if held[i].sum() else float("nan"),
                      conf[i, i] / conf[i].sum() if conf[i].sum() else float("nan")]
                     for i, e in enumerate(EXPRESSIONS)]
        s.table(["posed expression", "n", "recall, held out", "recall, committed model (in-sample)"
                 if in_sample else "recall, committed model"], per_class)
        s.figure("Confusion matrix, leave-one-performer-out (rows: posed label; counts, colour = row share).",
                 plots.confusion(ctx.figures / "tcce_confusion.png", held, EXPRESSIONS,
                                 "tcce_dev, leave-one-performer-out: confusion"))
    s.figure("Confusion matrix of the committed model through the analyzer" + (" (in-sample)." if in_sample else "."),
             plots.confusion(ctx.figures / "tcce_confusion_committed.png", conf, EXPRESSIONS,
                             "tcce_dev, committed model" + (" (in-sample)" if in_sample else "")))
    _neutral_photos(s, ctx, labels, probs)
    s.text("Where this stands: landmark/geometry-based six-class classifiers evaluated person-independently on "
           "posed databases (e.g. Cohn-Kanade, usually at the apex frame with the sequence's own neutral frame) "
           "are commonly reported well above 50%, often 70-90% — an orientation, not a like-for-like comparison "
           "(other data, other protocols).  The paper reports no per-image accuracy; it argues for the temporal "
           "course.  The held-out row is the honest number for this system on stills; the in-sample row is only "
           "an upper reference.")
    return s


def _held_out_rows(lopo, prior) -> list[list]:
    rows = []
    for name, run in (("leave-one-performer-out: model learned on the other performers (lab.model.evaluate)",
                       lopo), ("expert prior, no learning (saw no data)", prior)):
        if isinstance(run, str):
            rows.append([name, "n/a", f"not available: {run}"])
        else:
            y, yhat = run
            rows.append([name, len(y), float(np.mean(y == yhat)) if len(y) else float("nan")])
    return rows


def _committed_confusion(labels: dict, probs: dict) -> np.ndarray:
    """(6, 6) counts, rows the posed label, columns the arg max of the analyzer's probabilities."""
    conf = np.zeros((6, 6), int)
    for name, r in labels.items():
        if r["posed_label"] in EXPRESSIONS and name in probs:
            conf[EXPRESSIONS.index(r["posed_label"]), int(np.argmax(probs[name]))] += 1
    return conf


def _neutral_photos(s: Section, ctx: Context, labels: dict, probs: dict) -> None:
    neutral = np.array([probs[n] for n, r in labels.items() if r["posed_label"] == "neutral" and n in probs])
    if len(neutral):
        tv = 0.5 * np.abs(neutral - 1 / 6).sum(axis=1)
        s.text(f"Neutral photos ({len(neutral)}; each measured against its performer's calm reference, which "
               "it is part of, with the committed model): mean total-variation distance from uniform "
               f"{tv.mean():.3f} (0 = uniform, 0.833 = certain), median {np.median(tv):.3f}; "
               f"{np.mean(neutral.max(axis=1) < 0.3):.0%} have no probability above 0.3; most frequent argmax: "
               f"{EXPRESSIONS[int(np.bincount(neutral.argmax(axis=1), minlength=6).argmax())]}.")
        s.figure("Mean distribution on the neutral photos (± sd); dotted = uniform.",
                 plots.distribution_bars(ctx.figures / "tcce_neutral.png", neutral.mean(axis=0),
                                         neutral.std(axis=0), "tcce_dev neutral photos: P(expression)"))
