"""Report section: the time course on the CK+ sequences (Figs. 13/15) and how P moves on video_dev.

CK+ sequences (neutral onset -> apex, labelled): the committed model's filter on the analyzer's
FAPs of each sequence (frame 1 near uniform? the label the arg max at the apex? P(label)
rising through the onset?), and the same scores when the dynamics (transition, synthesis
gains) are refitted without the sequence's subject (`lab.model.dynamics`, leave-one-subject-
out).  video_dev: switches per second, the 99th percentile of |dp| between frames, the share of
frames at >= 0.99, the first half second (`lab.evaluation.temporal`).
"""

from __future__ import annotations

import numpy as np

from lab.evaluation import plots
from lab.evaluation.context import Context, Unavailable
from lab.evaluation.report import Section
from lab.evaluation.temporal import HEADER, dynamics_row, pooled_row
from lab.model.dynamics import filter_output, leave_one_subject_out, score_sequence, summary
from lab.shared_data import shared_data_root


def _sequences(ctx: Context, neutral: str = "session"):
    from lab.model.datasets import fap_code_version
    from lab.model.sequences import analyse_sequences, read_sequences

    root = shared_data_root()
    labels = None if root is None else root / "ckplus_dev" / "sequences" / "labels.tsv"
    if labels is None or not labels.is_file():
        raise Unavailable("ckplus_dev/sequences is not in ../shared/data")
    csvs = analyse_sequences(labels, ctx.cache / "sequences", fap_code_version(), neutral=neutral)
    return read_sequences(csvs, labels, "generic" if neutral == "generic" else "own")


def _ck_part(s: Section, ctx: Context) -> None:
    model = ctx.model()
    seqs = _sequences(ctx)
    scores = [score_sequence(model, q) for q in seqs]
    held, transitions = leave_one_subject_out(model, seqs)
    grid = {f"{q.name} ({q.label})": (filter_output(model, q), 30.0) for q in seqs}
    s.figure("Figs. 13/15 on CK+: P(expression) through each sequence, neutral onset (left) to apex (right); "
             "committed model, title = sequence (label).",
             plots.clip_grid(ctx.figures / "ckplus_sequences.png", grid, "CK+ sequences: P(expression) over time"))
    s.text(f"{len(seqs)} CK+ sequences of {len({q.subject for q in seqs})} subjects.  Per sequence: the largest "
           "probability on frame 1 (uniform = 0.167), the arg max on the apex (last) frame, P(label) there, and "
           "Kendall's tau of P(label) against time (1 = it rises on every frame).  The committed model's dynamics "
           "were fitted on these sequences (`python -m lab.model.dynamics`), so its rows are in-sample; the second "
           "row refits them without each subject, but the model's evidence tables were learned on CK+ photos, "
           "these sequences' apex frames included (`lab.model.datasets`), so it is held out in its dynamics only.")
    s.table(["sequence", "label", "frame 1: largest P", "apex: arg max", "apex: P(label)", "Kendall tau"],
            [[x.name, x.label, x.first_max, x.apex, x.apex_p, x.rise_tau] for x in scores])
    generic = [score_sequence(model, q) for q in _sequences(ctx, "generic")]
    rows = []
    for label, ss in (("committed model (in-sample)", scores),
                      ("dynamics refitted leave-one-subject-out (evidence tables still in-sample)", held),
                      ("measured against the generic face (`--neutral generic`: the generic reading), committed model",
                       generic)):
        rows.append([label, *summary(ss).values()])
    s.table(["", *summary(scores).keys()], rows)
    s.text("Held-out transitions (stay per frame at 30 fps, video-frame evidence weight): "
           + ", ".join(f"({t.stay:.3f}, {t.evidence_weight:.3f})" for t in transitions) + ".")


def _video_part(s: Section, ctx: Context) -> None:
    clips = ctx.clips()
    rows_now = [dynamics_row(name, ctx.analysis_probabilities(clip), np.arange(clip.n_frames) / clip.fps)
                for name, clip in clips.items()]
    video = [r for r in rows_now if r[0] != "demo"]
    s.text("video_dev (and the demo clip): how P(Theta) moves.  switches/s (shown) counts changes of the "
           "expression a viewer would name (neutral while the largest probability is <= 0.35); first 0.5 s: "
           "the largest probability in the first half second (<= 0.35: reads as neutral).  Command: "
           "`python -m lab.evaluation.temporal CLIP.csv ...`.")
    s.table(HEADER, rows_now + ([pooled_row(video, "mean over video_dev")] if video else []))


def temporal_section(ctx: Context) -> Section:
    s = Section("8. Time course: CK+ sequences and video_dev dynamics (Figs. 13, 15)")
    try:
        _ck_part(s, ctx)
    except Unavailable as exc:
        s.unavailable(f"CK+ sequences: {exc}")
    _video_part(s, ctx)
    return s
