"""Experiment 2, missing features (Fig. 14): whole frames, or only the mouth, blanked while the
expression rises; how far the filtered probability dips and how soon it recovers."""

from __future__ import annotations

import numpy as np

from lab.evaluation import plots
from lab.evaluation.context import Context, dominant
from lab.evaluation.report import Section
from lab.evaluation.system import filter_probabilities
from protocol.facs import MEASURED_KEYS, MEASURES
from protocol.vocabulary import EXPRESSIONS


def _recovery(diff: np.ndarray, after: int, tol: float = 0.02) -> int | None:
    for t in range(after + 1, len(diff)):
        if abs(diff[t]) < tol:
            return t - after
    return None


def missing_features(ctx: Context) -> Section:
    s = Section("2. Missing features (Fig. 14)")
    clip = ctx.smile_clip()
    model = ctx.model()
    p_full = ctx.analysis_probabilities(clip)
    d = dominant(p_full)
    target = p_full[:, d]
    lo, hi = np.nanmin(target), np.nanmax(target)
    onset = int(np.argmax(target >= lo + 0.5 * (hi - lo)))
    n = clip.n_frames
    isolated = [f for f in (onset - 1, onset + 1) if 0 < f < n]  # two single frames while it rises
    run = [f for f in range(onset + 14, onset + 19) if f < n]  # a longer loss, 5 frames
    blank_all = isolated + run
    rows_all = [None if t in blank_all else m for t, m in enumerate(clip.measures)]
    mouth = {k for k in MEASURED_KEYS if MEASURES[k].point.startswith(("8.", "2."))}
    rows_mouth = [({k: (None if k in mouth else v) for k, v in m.items()} if (t in blank_all and m) else m)
                  for t, m in enumerate(clip.measures)]
    p_all = filter_probabilities(rows_all, model, clip.fps)
    p_mouth = filter_probabilities(rows_mouth, model, clip.fps)
    s.figure(f"Fig. 14: clip {clip.name}, {EXPRESSIONS[d]} with every feature of the grey frames removed "
             "(dashed) against the complete run (solid).",
             plots.overlay(ctx.figures / "fig14_missing_all.png", p_full, p_all, ("all features", "frames blanked"),
                           clip.fps, f"Fig. 14: whole frames missing (grey), clip {clip.name}", shade=blank_all,
                           only=[EXPRESSIONS[d]]))
    s.figure("Only the mouth features (groups 2 and 8) missing in the grey frames: the eyes and brows carry on.",
             plots.overlay(ctx.figures / "fig14_missing_mouth.png", p_full, p_mouth,
                           ("all features", "mouth blanked"), clip.fps,
                           f"Mouth features missing (grey), clip {clip.name}", shade=blank_all,
                           only=[EXPRESSIONS[d]]))
    rows = []
    for label, p in (("whole frames", p_all), ("mouth features only", p_mouth)):
        diff = p_full[:, d] - p[:, d]
        for group, frames in (("isolated (2 frames)", isolated), ("run of 5 frames", run)):
            if not frames:
                continue
            dip = float(np.max(diff[frames]))
            rec = _recovery(diff, frames[-1])
            window = slice(min(frames) - 1, max(frames) + 1)
            step = float(np.max(np.abs(np.diff(p[:, d])[window])))
            step_full = float(np.max(np.abs(np.diff(p_full[:, d])[window])))
            rows.append([label, group, ", ".join(map(str, frames)), float(p_full[frames, d].mean()), dip,
                         float(np.max(np.abs(diff[frames]))), step, step_full,
                         "never" if rec is None else rec])
    s.text(f"Clip {clip.name}, dominant expression {EXPRESSIONS[d]} (its probability runs {lo:.2f} → {hi:.2f}; "
           f"half-way at frame {onset}).  Dip = largest drop of P({EXPRESSIONS[d]}) below the complete run "
           "during the gap (negative: it rose instead); step = largest frame-to-frame change of P in and around the gap, "
           "for the blanked and for the complete run; recovery = frames "
           "after the gap until P is back within 0.02 of the complete run.  A direct FAP stream would instead "
           "show the missing FAPs' full values vanishing (a jump of the whole FAP amplitude) or freeze them.")
    s.table(["what is missing", "gap", "frames", f"mean P({EXPRESSIONS[d]}), complete run", "dip (negative = rose)",
             "max |Δp| vs complete", "largest step, blanked run", "largest step, complete run",
             "recovery (frames)"], rows)
    return s
