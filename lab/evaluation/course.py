"""Experiment 1, the temporal course of expressions (Figs. 13, 15, 16, 17, 20, 21): the ideal
course the paper draws by hand, and the six probabilities over time on every real clip."""

from __future__ import annotations

import numpy as np

from lab.evaluation import plots
from lab.evaluation.context import Context, Unavailable, dominant
from lab.evaluation.report import Section
from lab.evaluation.system import synthesized_fap_intensities
from protocol.facs import AU_FAPS, MEASURES, TABLE_V
from protocol.vocabulary import EXPRESSIONS


def ideal_course(frames_per_expression: int = 40, gap: int = 8) -> tuple[np.ndarray, list[tuple[str, int, int]]]:
    """Fig. 20: each expression in turn goes neutral -> apex -> neutral (raised-cosine intensity);
    P = a * one-hot + (1 - a) * uniform, so a neutral face is the uniform distribution."""
    n = len(EXPRESSIONS)
    rows, spans = [], []
    uniform = np.full(n, 1.0 / n)
    for i, e in enumerate(EXPRESSIONS):
        rows += [uniform] * gap
        start = len(rows)
        a = np.sin(np.linspace(0, np.pi, frames_per_expression)) ** 2
        onehot = np.eye(n)[i]
        rows += [x * onehot + (1 - x) * uniform for x in a]
        spans.append((e, start, len(rows)))
    rows += [uniform] * gap
    return np.array(rows), spans


def _expression_faps(expression: str) -> list[str]:
    """FAP nodes (as plot labels) the expression's AUs move (Tables V and III)."""
    aus = {au for g in TABLE_V[expression].primary + TABLE_V[expression].auxiliary for au in g}
    keys = {k for au in aus for k in AU_FAPS[au]}
    return [f"FAP{k}" for k in MEASURES if k in keys]


def _intensity_series(p_run: np.ndarray, model) -> dict[str, np.ndarray]:
    rows = [synthesized_fap_intensities(p, model) for p in p_run]
    return {f"FAP{k}": np.array([r[k] for r in rows]) for k in rows[0]}


def temporal_course(ctx: Context) -> Section:
    s = Section("1. Temporal course of expressions (Figs. 13, 15, 16, 17, 20, 21)")
    model = ctx.model()
    _ideal(s, ctx, model)  # the synthetic ideal curve first: it needs no data
    try:
        clips = ctx.clips()
    except Unavailable as exc:
        s.unavailable(f"real clips: {exc}")
        return s
    _real_clips(s, ctx, model, clips)
    return s


def _ideal(s: Section, ctx: Context, model) -> None:
    """Figs. 16, 20, 21 and the rise table, from the ideal course."""
    p_ideal, spans = ideal_course()
    happy_p = p_ideal[spans[0][1] - 4: spans[0][2] + 4]
    happy = _intensity_series(happy_p, model)
    s.figure("Fig. 16: an ideal happiness curve (top) and the FAP intensities P(FAP = true) the synthesis BN "
             "reconstructs from it (bottom); Table V's happiness FAPs in colour.",
             plots.ideal_and_faps(ctx.figures / "fig16_happiness_faps.png", happy_p, happy,
                                  _expression_faps("happiness"), "reconstructed FAP intensity (happiness)",
                                  "P(FAP = true)"))
    fig20 = plots.clip_probabilities(ctx.figures / "fig20_ideal_course.png", p_ideal, 0,
                                     "Fig. 20: ideal course, each expression neutral → apex → neutral (frames)")
    s.figure("Fig. 20: the manually created ideal distribution.", fig20)
    full = _intensity_series(p_ideal, model)
    panels = {}
    for e, a, b in spans:
        sl = slice(max(0, a - 4), b + 4)
        panels[e] = ({k: v[sl] for k, v in full.items()}, _expression_faps(e))
    s.figure("Fig. 21: reconstructed FAP intensities during each expression's ideal course "
             "(x: frames into the segment; coloured = FAPs of that expression's AUs).",
             plots.six_fap_panels(ctx.figures / "fig21_ideal_faps.png", panels,
                                  "Fig. 21: reconstructed FAP intensities for the ideal course", "P(FAP = true)"))
    # how strongly each expression's own FAPs dominate at its apex
    rows = []
    for e, a, b in spans:
        apex = (a + b) // 2
        own = [k for k in _expression_faps(e) if k in full]
        other = [k for k in full if k not in own]
        rise = {k: full[k][apex] - full[k][a - 1] for k in full}
        top = sorted(rise, key=rise.get, reverse=True)[:4]
        rows.append([e, ", ".join(top), float(np.mean([rise[k] for k in own])) if own else float("nan"),
                     float(np.mean([rise[k] for k in other])) if other else float("nan")])
    s.text("Rise of P(FAP = true) from neutral to apex on the ideal course: the four FAPs that rise most, "
           "and the mean rise of the expression's own FAPs (Tables V + III) against all others.")
    s.table(["expression", "top-4 rising FAPs", "mean rise, own FAPs", "mean rise, other FAPs"], rows)


def _real_clips(s: Section, ctx: Context, model, clips: dict) -> None:
    """Figs. 13, 15, 17 and the per-clip table, from the analysed clips."""
    grid, table = {}, []
    for name, clip in clips.items():
        p = ctx.analysis_probabilities(clip)
        grid[name] = (p, clip.fps)
        d = dominant(p)
        sent = clip.probabilities
        same = float(np.nanmax(np.abs(sent - p))) if np.isfinite(sent).any() else float("nan")
        table.append([name, clip.n_frames, f"{clip.fps:g}", f"{100 * clip.success_rate:.0f}%", EXPRESSIONS[d],
                      float(np.nanmax(p[:, d])), float(np.mean(p[: max(1, int(clip.fps // 2)), d])), same])
    s.figure("Figs. 13/15: the six probabilities over time on every real clip (analysis DBN on the "
             "analyzer's measured FAPs; dotted line = uniform = neutral).",
             plots.clip_grid(ctx.figures / "fig15_real_clips.png", grid,
                             "Figs. 13/15: P(expression) over time on real clips"))
    smile = ctx.smile_clip()
    p = ctx.analysis_probabilities(smile)
    s.figure(f"Fig. 13: clip {smile.name} (neutral → smile).",
             plots.clip_probabilities(ctx.figures / f"fig13_{smile.name}.png", p, smile.fps,
                                      f"Fig. 13: P(expression) over time, clip {smile.name}"))
    s.figure(f"Fig. 17: FAP intensities reconstructed at the synthesis end from clip {smile.name}'s "
             "probabilities.",
             plots.ideal_and_faps(ctx.figures / f"fig17_{smile.name}_faps.png", p, _intensity_series(p, model),
                                  _expression_faps("happiness"),
                                  f"Fig. 17: reconstructed FAP intensity, clip {smile.name}", "P(FAP = true)"))
    s.text("Per clip: the dominant expression (largest peak), its peak probability, its mean over the first "
           "half second (the clips start neutral, so this should be near 1/6 = 0.167), and the largest "
           "difference between the probabilities the analyzer's CSV holds and a fresh filter run on its FAPs "
           "(0 = the CSV is reproducible; n/a = the CSV has no probabilities).")
    s.table(["clip", "frames", "fps", "face found", "dominant", "peak P", "P in first 0.5 s",
             "CSV vs recomputed (max |Δp|)"], table)
