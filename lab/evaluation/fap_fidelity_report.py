"""Report section: per FAP and clip, the measured FAP against the one the synthesis end rebuilds.

The measured FAPs are the analyzer's (the cached ``--csv`` of each clip); the rebuilt ones come
from ``python -m synthesizer replay`` of the recording the same analyzer run wrote: the whole
shipped path, wire bytes included (`lab.evaluation.fap_fidelity` defines the numbers).
"""

from __future__ import annotations

import logging

import numpy as np

from lab.evaluation.clips import ClipUnavailable, replay_to_csv
from lab.evaluation.context import Context, Unavailable
from lab.evaluation.fap_fidelity import (
    GROUPS,
    MIN_RANGE_FAPU,
    NOISE_FACTOR,
    FidelityError,
    clip_fidelity,
    per_fap_rows,
    read_fap_table,
    summary_rows,
)
from lab.evaluation.fap_sequence import CODED_FAPS, faps_from_measures
from lab.evaluation.report import Section

log = logging.getLogger(__name__)


def _clip_scores(ctx: Context):
    out, notes = [], []
    for name, clip in ctx.clips().items():
        if clip.recording is None or not clip.recording.is_file():
            notes.append(f"{name}: no recording")
            continue
        try:
            rebuilt = read_fap_table(replay_to_csv(clip.recording, ctx.cache / "replay" / f"{name}.csv", name))
            n = clip.n_frames
            if any(len(v) < n for v in rebuilt.values()):
                raise FidelityError(f"{name}: the replay has fewer frames than the analyzer's CSV")
            measured = faps_from_measures(clip.measures)
            out.append(clip_fidelity(name, {f: measured[:, j] for j, f in enumerate(CODED_FAPS)},
                                     {f: v[:n] for f, v in rebuilt.items()}))
        except (ClipUnavailable, FidelityError) as exc:
            notes.append(str(exc))
            log.warning("%s", exc)
    if not out:
        raise Unavailable("no clip could be replayed (" + "; ".join(notes or ["no clips"]) + ")")
    return out, notes


def _nine_byte_scores(ctx: Context) -> list:
    """The same comparison for the six probabilities alone: the recorded P(Theta) through the
    9-byte frame and `FapSynthesizer` (what a 9-byte session rebuilds), no residual layer."""
    from lab.evaluation.temporal import rebuilt_faps

    model, out = ctx.model(), []
    for name, clip in ctx.clips().items():
        if np.isfinite(clip.probabilities).all():
            measured = faps_from_measures(clip.measures)
            out.append(clip_fidelity(name, {f: measured[:, j] for j, f in enumerate(CODED_FAPS)},
                                     rebuilt_faps(clip.probabilities, model)))
    return out


def _summary_with_video_dev(clips) -> tuple[list[str], list[list[object]]]:
    header, rows = summary_rows(clips)
    video_dev = [c for c in clips if c.name != "demo"]
    if video_dev and len(video_dev) < len(clips):
        _, pooled = summary_rows(video_dev)
        rows.insert(-1, ["video_dev clips", *pooled[-1][1:]])
    return header, rows


def fap_fidelity_section(ctx: Context) -> Section:
    s = Section("7. FAP fidelity: measured vs rebuilt FAPs")
    clips, notes = _clip_scores(ctx)
    header, rows = _summary_with_video_dev(clips)
    groups = "; ".join(f"{g}: FAPs {', '.join(map(str, f))}" for g, f in GROUPS.items())
    s.text(f"Per clip, the Pearson correlation r between each FAP the analyzer measured and the FAP the "
           f"synthesizer rebuilt from the recorded wire bytes (`python -m synthesizer replay REC --csv`), over "
           f"the frames where it was measured, and its RMSE in FAPU; the medians are over the FAPs that move "
           f"(5th..95th percentile span ≥ {MIN_RANGE_FAPU:g} FAPU and ≥ {NOISE_FACTOR:g}× the frame-to-frame "
           f"jitter).  A rebuilt FAP that stays constant while the measured one moves counts as r = 0.  "
           f"Pooled rows take the median over all (clip, FAP) pairs.  Groups: {groups}.  Command: "
           f"`python -m lab.evaluation.fap_fidelity MEASURED.csv REBUILT.csv ...`.",
           *[f"note: {n}" for n in notes])
    s.text("As replayed from each clip's recording (the layout the analyzer negotiated: the 9 bytes, plus the "
           "residual layer where the session has one):")
    s.table(header, rows)
    nine = _nine_byte_scores(ctx)
    if nine:
        s.text("The six probabilities alone: the same recorded P(Theta) through the 9-byte frame and the "
               "synthesis BN's calibrated Eq. 11 (`protocol.model.synthesis`), no residual layer - what a "
               "9-byte session rebuilds (in-process; `python -m lab.evaluation.temporal CLIP.csv --as-sent "
               "--fidelity` prints it):")
        s.table(*_summary_with_video_dev(nine))
    s.text("Every moving FAP of every clip (as replayed):")
    s.table(*per_fap_rows(clips))
    return s
