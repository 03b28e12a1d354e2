"""Experiment 3, fidelity of the reconstructed expression (Fig. 23): the probabilities at the
analysis end against those the synthesis end's FAPs give back, through the 9-byte wire."""

from __future__ import annotations

import numpy as np

from lab.evaluation import plots
from lab.evaluation.context import Context, dominant
from lab.evaluation.report import Section
from lab.evaluation.system import fidelity
from protocol.vocabulary import EXPRESSIONS


def fidelity_section(ctx: Context) -> Section:
    s = Section("3. Fidelity of the reconstructed expression (Fig. 23)")
    clips = ctx.clips()
    rows = []
    for name, clip in clips.items():
        p = ctx.analysis_probabilities(clip)
        received, p_syn, total = ctx.nine_byte(clip)
        f = fidelity(p, p_syn)
        d = dominant(p)
        fd = fidelity(p[:, d], p_syn[:, d])
        rows.append([name, clip.n_frames, f.correlation, f.mad, f.max_abs, EXPRESSIONS[d], fd.correlation, fd.mad,
                     float(np.max(np.abs(received - p)))])
    clip = ctx.smile_clip()
    p = ctx.analysis_probabilities(clip)
    _, p_syn, _ = ctx.nine_byte(clip)
    s.figure(f"Fig. 23: clip {clip.name}, P(happiness) from the measured FAPs at the analysis end (solid) and "
             "from the FAPs reconstructed at the synthesis end, fed back into the analysis DBN (dashed).",
             plots.overlay(ctx.figures / "fig23_fidelity.png", p, p_syn, ("analysis end", "synthesis end"),
                           clip.fps, f"Fig. 23: original vs reconstructed expression, clip {clip.name}",
                           only=["happiness"]))
    s.figure(f"The same for all six probabilities, clip {clip.name}.",
             plots.overlay(ctx.figures / "fig23_fidelity_all.png", p, p_syn, ("analysis", "synthesis"),
                           clip.fps, f"All six probabilities, analysis vs synthesis end, clip {clip.name}"))
    s.text("Per clip: correlation and mean absolute difference (MAD) of all six probabilities over all frames, "
           "the largest single difference, the same two numbers for the clip's dominant expression alone, and "
           "the largest change the 9-byte quantisation alone made to any probability.")
    s.table(["clip", "frames", "corr (6 probs)", "MAD", "max |Δp|", "dominant", "corr (dominant)",
             "MAD (dominant)", "9-byte quantisation max |Δp|"], rows)
    return s
