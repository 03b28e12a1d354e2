"""Report section 9, and the layered stream's row in section 6: the residual layer (issue 11).

Every figure here is held out: each video_dev clip is rebuilt with a basis fitted on the other
clips, the demo clip with one fitted on all of video_dev (`lab.model.residual.leave_one_out`),
through the analyzer's encoder and the synthesizer's decoder.  The clips' layered recordings
also drive the frames shown, through the shipped render path (`synthesizer.pipeline`).
"""

from __future__ import annotations

import numpy as np

from lab.evaluation import plots
from lab.evaluation.clips import AnalysedClip, ClipUnavailable
from lab.evaluation.context import Context, Unavailable
from lab.evaluation.fap_fidelity import clip_fidelity, median_r
from lab.evaluation.fap_sequence import CODED_FAPS
from lab.evaluation.report import Section
from lab.model.residual import HeldOut, clip_data, held_out_rows, leave_one_out
from protocol.residual import EYEBALL_FAPS

WINK_CLIPS = ("d3", "d7")  # a wink and eyes squeezed shut (video_dev observations.tsv)
SHUT = 0.1  # an eye open less than this share of its neutral opening is shut
LIDS = ((19, "left", "3.1", "3.3"), (20, "right", "3.2", "3.4"))


def held_out(ctx: Context) -> dict[str, HeldOut]:
    """Every clip's held-out runs (computed once per report)."""
    if "residual" not in ctx._memo:
        data = {}
        for name, clip in ctx.clips().items():
            try:
                data[name] = clip_data(clip)
            except ClipUnavailable as exc:
                ctx.clip_notes.append(str(exc))
        if sum(n != "demo" for n in data) < 3:
            raise Unavailable("fewer than 3 video_dev clips with a layered recording")
        ctx._memo["residual"] = {h.name: h for h in leave_one_out(data, ctx.model())}
    return ctx._memo["residual"]


def coded_median_r(measured: dict[str, np.ndarray], decoded: dict[str, np.ndarray]) -> float:
    """Median r over every (clip, moving FAP) of the FAPs a coder carries: (frames, len(CODED_FAPS))
    arrays by clip, measured and decoded (the issue's figure, for any coder)."""
    scores = [s for name, m in measured.items()
              for s in clip_fidelity(name, {f: m[:, j] for j, f in enumerate(CODED_FAPS)},
                                     {f: decoded[name][:, j] for j, f in enumerate(CODED_FAPS)}).moving()]
    return median_r(scores)


def rebuilt_sequences(ctx: Context, way: str) -> dict[str, np.ndarray]:
    """(frames, len(CODED_FAPS)) per clip: what the synthesis end rebuilds, ``way`` "nine_byte" (the
    expression model alone: no basis, so any number of clips) or "layered" (held out)."""
    if way == "nine_byte":
        from lab.model.residual import replay_clip
        from protocol.model import FapSynthesizer
        synth = FapSynthesizer(ctx.model().replace(residual=None))
        runs = {n: replay_clip(clip_data(c), synth, layered=False) for n, c in ctx.clips().items()}
    else:
        runs = {n: h.layered_faps for n, h in held_out(ctx).items()}
    return {n: np.column_stack([faps[f] for f in CODED_FAPS]) for n, faps in runs.items()}


def stream_bytes(clip: AnalysedClip) -> int:
    """Bytes of one layered frame, as the clip's recording holds them."""
    from protocol.recording import read_recording
    return read_recording(clip.recording).header.frame_bytes


# ---- section 8 --------------------------------------------------------------------------

def _lid_openings(faps: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    """The avatar's eye opening (share of its neutral) per frame for FAPs 19/20, as drawn: the
    shipped reading of the values (`synthesizer.interpretation`) on the face model's tables."""
    from synthesizer.pipeline import default_interpreter, default_rig
    rig, interpret = default_rig(), default_interpreter()
    face = rig.model
    out = {fap: [] for fap, *_ in LIDS}
    for t in range(len(faps[19])):
        v = rig.deform(interpret({n: float(a[t]) for n, a in faps.items() if n in rig.faps}))
        for fap, _, top, bottom in LIDS:
            opening = face.point(top)[1] - face.point(bottom)[1]
            out[fap].append((v[face.feature_vertices[top], 1] - v[face.feature_vertices[bottom], 1]) / opening)
    return {k: np.array(v) for k, v in out.items()}


def _measured_shut(h: HeldOut) -> dict[int, np.ndarray]:
    """Frames where the person's eye was shut: the upper lid came down to the lower one (FAPs 19/21, 20/22)."""
    return {fap: h.measured[fap] + h.measured[fap + 2] >= (1 - SHUT) * 1024 for fap, *_ in LIDS}


def _wink_rows(ctx: Context, results: dict[str, HeldOut]):
    rows, figures = [], []
    for name in WINK_CLIPS:
        h = results.get(name)
        if h is None:
            continue
        shut = _measured_shut(h)
        drawn = {way: _lid_openings(getattr(h, f"{way}_faps")) for way in ("layered", "nine_byte")}
        for fap, side, *_ in LIDS:
            person = shut[fap]
            avatar = drawn["layered"][fap] < SHUT
            rows.append([name, f"{side} (FAP {fap})", int(person.sum()), int((person & avatar).sum()),
                         int((~person & avatar).sum()), int((person & (drawn["nine_byte"][fap] < SHUT)).sum())])
        figures.append((name, h, shut, drawn))
    return rows, figures


def _frame_strip(ctx: Context, name: str, shut: dict[int, np.ndarray]) -> list[tuple[str, list]]:
    """Video frame, the avatar with the layer, the avatar from 9 bytes: for a wink, both shut, open."""
    import cv2

    from protocol.recording import read_recording
    from synthesizer.pipeline import FrameRenderer
    clip = ctx.clips()[name]
    frames = read_recording(clip.recording).frames
    h = held_out(ctx)[name]
    closure = {fap: np.nan_to_num(h.measured[fap] + h.measured[fap + 2], nan=0.0) for fap in (19, 20)}
    left, right = shut[19], shut[20]
    picks = []  # the clearest frame of each kind: the widest wink, the tightest shut, the most open
    for label, mask, score in (("wink (one eye shut)", left ^ right, np.abs(closure[19] - closure[20])),
                               ("both shut", left & right, np.minimum(closure[19], closure[20])),
                               ("open", ~(left | right), -np.maximum(closure[19], closure[20]))):
        idx = np.flatnonzero(mask)
        if len(idx):
            picks.append((label, int(idx[np.argmax(score[idx])])))
    cap = cv2.VideoCapture(str(clip.path))
    video = {}
    for t in range(max(t for _, t in picks) + 1):
        ok, image = cap.read()
        if not ok:
            break
        if t in {t for _, t in picks}:
            video[t] = cv2.cvtColor(cv2.resize(image, (240, 240 * image.shape[0] // image.shape[1])), cv2.COLOR_BGR2RGB)
    cap.release()
    renderer = FrameRenderer(240, 240)
    try:
        rows = {"video": [], "with the layer (16 B)": [], "9 bytes": []}
        for label, t in picks:
            f = frames[t]
            rows["video"].append((f"{label}, frame {t}", video.get(t, np.zeros((240, 240, 3), np.uint8))))
            rows["with the layer (16 B)"].append((label, renderer.render_frame(f).image))
            rows["9 bytes"].append((label, renderer.render(f.probabilities, f.yaw, f.pitch, f.roll)))
    finally:
        renderer.close()
    return rows


def residual_section(ctx: Context) -> Section:
    s = Section("9. The residual layer: jaw, lids and gaze (issue 11)")
    results = held_out(ctx)
    s.text("A layered session sends 16 bytes a frame: the 9 bytes, then the jaw (FAP 3), both upper lids "
           "(19, 20), the gaze of both eyes (yaw 23/24, pitch 25/26) and two learned components that correct "
           "every other FAP (`protocol.residual`, `protocol.model.residual`).  Held out: each video_dev clip "
           "rebuilt with a basis fitted on the other eight, the demo clip with one fitted on all nine "
           "(`python -m lab.model.residual evaluate` prints the same table).  Per (clip, moving FAP) the "
           "correlation of measured and rebuilt FAP (section 7's definitions), medians over them; "
           "'direct only' = the five direct channels without a basis.")
    s.table(*held_out_rows(list(results.values())))
    per_fap = []
    for fap in [*CODED_FAPS, *EYEBALL_FAPS]:
        moving = [(h.nine_byte, h.layered) for h in results.values()]
        nine = [x for a, _ in moving for x in a.moving([fap])]
        layered = [x for _, b in moving for x in b.moving([fap])]
        if layered:
            per_fap.append([fap, len(layered), median_r(nine), median_r(layered)])
    s.text("Per FAP, over the clips where it moves:")
    s.table(["FAP", "clips", "median r, 9 bytes", "median r, layered (held out)"], per_fap)
    rows, figures = _wink_rows(ctx, results)
    if not rows:
        s.unavailable(f"winks: none of {WINK_CLIPS} was analysed")
        return s
    s.text(f"Winks and eyes squeezed shut ({', '.join(WINK_CLIPS)}): a frame's eye is shut for the person when "
           f"its upper lid came down to the lower one (FAP 19 + 21, or 20 + 22, at least {1 - SHUT:.0%} of the "
           f"neutral opening), for the avatar when its drawn opening is under {SHUT:.0%} of its neutral one "
           "(the face model's lids, posed as the synthesizer poses them).")
    s.table(["clip", "eye", "frames shut (person)", "avatar shut there", "avatar shut elsewhere",
             "9-byte avatar shut there"], rows)
    for name, h, shut, drawn in figures:
        series = {f"FAP {fap} measured": h.measured[fap] for fap, *_ in LIDS}
        series.update({f"FAP {fap} rebuilt, layered": h.layered_faps[fap] for fap, *_ in LIDS})
        series.update({f"FAP {fap} rebuilt, 9 bytes": h.nine_byte_faps[fap] for fap, *_ in LIDS})
        s.figure(f"Clip {name}: the upper lids measured and rebuilt (IRISD; 1024 = the neutral eye's opening).",
                 plots.lid_traces(ctx.figures / f"residual_lids_{name}.png", series, shut,
                                  f"Upper eyelids, clip {name}: measured vs rebuilt (grey: an eye shut)"))
        s.figure(f"Clip {name}: the video frame, the avatar with the layer, the avatar from 9 bytes alone.",
                 plots.image_rows(ctx.figures / f"residual_frames_{name}.png", _frame_strip(ctx, name, shut),
                                  f"Clip {name}: winks and closed eyes"))
    return s


# ---- section 6's row --------------------------------------------------------------------

def bitrate_row(ctx: Context, seqs: dict[str, np.ndarray], table: list[list]) -> tuple[list, str]:
    """The layered stream's row of the bit-rate table (columns as section 6's) and a sentence
    placing it against the zero-delay coders at equal FAP fidelity."""
    from lab.evaluation.coding import rms_error
    from lab.evaluation.fap_sequence import measures_from_faps
    from lab.evaluation.system import fidelity, filter_probabilities

    clips = ctx.clips()
    try:
        rebuilt = rebuilt_sequences(ctx, "layered")
    except Unavailable as exc:  # too few clips to hold any out
        return (["this system + residual layer (9 + 7 bytes; held out)", *(["n/a"] * 9)],
                f"The layered stream's row needs held-out runs: {exc}.")
    frames = sum(c.n_frames for c in clips.values())
    bpf = sum(stream_bytes(c) * c.n_frames for c in clips.values()) / frames
    fids, errs = [], []
    for name, clip in clips.items():
        p_dec = filter_probabilities([measures_from_faps(v) for v in rebuilt[name]], ctx.model(), clip.fps)
        f = fidelity(ctx.analysis_probabilities(clip), p_dec)
        fids.append((f.correlation, f.mad))
        errs.append(rms_error(seqs[name], rebuilt[name]))
    r = coded_median_r(seqs, rebuilt)
    row = ["this system + residual layer (9 + 7 bytes; held out)", bpf, bpf * 8, bpf * 8 * 30 / 1000,
           f"{bpf:.0f} (per frame)", 0, float(np.nanmean(errs)), float(np.nanmean([c for c, _ in fids])),
           float(np.nanmean([m for _, m in fids])), r]
    rivals = sorted((t[1], t[0], t[9]) for t in table if t[5] == 0 and isinstance(t[9], float) and t[9] >= r)
    if rivals:
        b, label, rr = rivals[0]
        verdict = (f"At equal FAP fidelity (median r ≥ {r:.3f} over the moving FAPs) the cheapest zero-delay coder "
                   f"here is '{label}' at {b:.1f} bytes/frame (r {rr:.3f}) against the layered stream's {bpf:.0f}, "
                   "fixed; the layered stream also carries the gaze (FAPs 23-26, not in this table) and the "
                   "cheeks 41/42, and keeps the 9-byte design's zero delay and robustness.")
    else:
        verdict = (f"No zero-delay coder in this table reaches the layered stream's FAP fidelity (median r {r:.3f} "
                   f"over the moving FAPs) at any of its rates; the layered stream sends {bpf:.0f} bytes a frame.")
    return row, verdict
