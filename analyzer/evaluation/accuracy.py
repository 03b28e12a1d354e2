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
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from analyzer.evaluation import plots
from analyzer.evaluation.clips import PROJECT_ROOT, _file_hash, data_root
from analyzer.evaluation.experiments import Context, Unavailable
from analyzer.evaluation.report import Section
from protocol.vocabulary import EXPRESSIONS

log = logging.getLogger(__name__)
TIMEOUT_S = 900


def _analyse_photos(ctx: Context, folder: Path, labels: Path) -> Path:
    ctx.cache.mkdir(parents=True, exist_ok=True)
    cached = ctx.cache / f"tcce-{_file_hash(labels)}-{ctx.version}.csv"
    if cached.is_file():
        return cached
    tmp = cached.with_suffix(".partial.csv")
    cmd = [sys.executable, "-m", "analyzer", str(folder / "images"), "--stills", "--neutral-from-labels",
           str(labels), "--csv", str(tmp), "--quiet"]
    log.info("analysing tcce_dev: %s", " ".join(cmd))
    try:
        proc = subprocess.run(cmd, cwd=PROJECT_ROOT, env=dict(os.environ, PYTHONPATH=str(PROJECT_ROOT)),
                              capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise Unavailable(f"the analyzer took longer than {TIMEOUT_S} s on tcce_dev") from None
    if proc.returncode != 0 or not tmp.is_file():
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise Unavailable(f"`python -m analyzer ... --stills` failed (exit {proc.returncode}): {last}")
    tmp.replace(cached)
    for stale in ctx.cache.glob("tcce-*.csv"):  # older code versions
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


def accuracy(ctx: Context) -> Section:
    s = Section("5. Accuracy on real faces (tcce_dev)")
    root = data_root()
    folder = root / "tcce_dev" if root else None
    if folder is None or not (folder / "labels_all.tsv").is_file():
        raise Unavailable("../shared/data/tcce_dev/labels_all.tsv is absent")
    labels_path = folder / "labels_all.tsv"
    with open(labels_path, newline="") as f:
        labels = {Path(r["path"]).name: r for r in csv.DictReader(f, delimiter="\t")}
    probs = _read(_analyse_photos(ctx, folder, labels_path))
    if not probs:
        raise Unavailable("the analyzer produced no probabilities for the tcce_dev photos")
    n_labelled = sum(1 for r in labels.values() if r["posed_label"] in EXPRESSIONS)
    rows, conf = [], np.zeros((6, 6), int)
    for subset, keep in (("all photos", lambda r: True), ("curated (clearest agreement)",
                                                          lambda r: r.get("curated") == "yes")):
        for truth in ("posed_label", "observer_max_label"):
            hits = total = 0
            for name, r in labels.items():
                if not keep(r) or r["posed_label"] not in EXPRESSIONS or r[truth] not in EXPRESSIONS or name not in probs:
                    continue
                pred = int(np.argmax(probs[name]))
                total += 1
                hits += EXPRESSIONS[pred] == r[truth]
                if subset == "all photos" and truth == "posed_label":
                    conf[EXPRESSIONS.index(r[truth]), pred] += 1
            rows.append([subset, truth.replace("_", " "), total, hits / total if total else float("nan")])
    found = sum(1 for n, r in labels.items() if r["posed_label"] in EXPRESSIONS and n in probs)
    s.text(f"{found} of {n_labelled} expression photos analysed (a photo is left out when no face or no "
           "neutral reference is found); neutral photos are not counted here.  Top-1 = the most probable of the six; chance = 1/6 = 0.167.")
    s.table(["photos", "truth", "n", "top-1 accuracy"], rows)
    per_class = [[e, int(conf[i].sum()), conf[i, i] / conf[i].sum() if conf[i].sum() else float("nan")]
                 for i, e in enumerate(EXPRESSIONS)]
    s.table(["posed expression", "n", "recall"], per_class)
    s.figure("Confusion matrix on all tcce_dev expression photos (rows: posed label; counts, colour = row share).",
             plots.confusion(ctx.figures / "tcce_confusion.png", conf, EXPRESSIONS,
                             "tcce_dev, person-independent: confusion (posed label)"))
    neutral = np.array([probs[n] for n, r in labels.items() if r["posed_label"] == "neutral" and n in probs])
    if len(neutral):
        tv = 0.5 * np.abs(neutral - 1 / 6).sum(axis=1)
        s.text(f"Neutral photos ({len(neutral)}; each measured against its performer's neutral reference, which "
               "it is part of): mean total-variation distance from uniform "
               f"{tv.mean():.3f} (0 = uniform, 0.833 = certain), median {np.median(tv):.3f}; "
               f"{np.mean(neutral.max(axis=1) < 0.3):.0%} have no probability above 0.3; most frequent argmax: "
               f"{EXPRESSIONS[int(np.bincount(neutral.argmax(axis=1), minlength=6).argmax())]}.")
        s.figure("Mean distribution on the neutral photos (± sd); dotted = uniform.",
                 plots.distribution_bars(ctx.figures / "tcce_neutral.png", neutral.mean(axis=0),
                                         neutral.std(axis=0), "tcce_dev neutral photos: P(expression)"))
    s.text("Published landmark/geometry-based person-independent results on posed six-class data are typically "
           "in the 60-90% range (e.g. Cohn-Kanade with tracked landmarks and person-specific neutral frames, "
           "chance 17%); the paper itself reports no per-image accuracy (it argues for the temporal course).  "
           "This model's CPTs are expert priors (protocol/model/prior.py) unless a learned model is committed; "
           "a single still gives the DBN one update from its prior, so the numbers above are a floor for what "
           "the video path does, and they are not tuned on these photos.")
    return s
