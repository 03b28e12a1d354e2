"""The paper's Section VII experiments, and the bit-rate comparison, regenerated from the code.

Each experiment is a function ``(ctx) -> Section``; `run_all` catches what one of them
cannot do (no data, a part of the system not there yet) and reports it as a
"not available: <reason>" line, so the report always gets written.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lab.evaluation import dct, pca, plots, predictive
from lab.evaluation.clips import (
    AnalysedClip,
    ClipUnavailable,
    analyse,
    clip_name,
    code_version,
    real_clips,
)
from lab.evaluation.coding import CodingResult, rms_error
from lab.evaluation.fap_sequence import CODED_FAPS, faps_from_measures, measures_from_faps
from lab.evaluation.report import Section
from lab.evaluation.system import (
    ModelUnavailable,
    fidelity,
    filter_probabilities,
    load_model,
    nine_byte_fidelity,
    synthesized_fap_intensities,
)
from lab.shared_data import shared_data_root
from protocol.facs import AU_FAPS, MEASURED_KEYS, MEASURES, TABLE_V
from protocol.vocabulary import EXPRESSIONS

log = logging.getLogger(__name__)

FPS_FOR_RATES = 30.0
SMILE_CLIPS = ("d0", "demo")  # clips that go neutral -> smile, best first


class Unavailable(RuntimeError):
    """An experiment cannot run here; the message is the one-line reason."""


@dataclass
class Context:
    out: Path
    max_frames: int = 360
    clips_filter: tuple[str, ...] = ()
    _clips: dict[str, AnalysedClip] | None = None
    clip_notes: list[str] = field(default_factory=list)
    _memo: dict = field(default_factory=dict)

    @property
    def figures(self) -> Path:
        return self.out / "figures"

    @property
    def cache(self) -> Path:
        return self.out / "cache"

    def model(self):
        try:
            return load_model()
        except ModelUnavailable as exc:
            raise Unavailable(str(exc)) from None

    @property
    def version(self) -> str:
        if "version" not in self._memo:
            self._memo["version"] = code_version()
        return self._memo["version"]

    def clips(self) -> dict[str, AnalysedClip]:
        if self._clips is None:
            self._clips = {}
            for path in real_clips():
                name = clip_name(path)
                if self.clips_filter and name not in self.clips_filter:
                    continue
                try:
                    clip = analyse(path, self.cache, self.max_frames, self.version)
                except ClipUnavailable as exc:
                    self.clip_notes.append(str(exc))
                    log.warning("%s", exc)
                    continue
                if clip.n_frames > self.max_frames:
                    self.clip_notes.append(f"{name}: capped at {self.max_frames} of {clip.n_frames} frames")
                    clip = replace(clip, measures=clip.measures[: self.max_frames],
                                   probabilities=clip.probabilities[: self.max_frames],
                                   pose_deg=clip.pose_deg[: self.max_frames],
                                   eyeballs=None if clip.eyeballs is None else clip.eyeballs[: self.max_frames])
                self._clips[name] = clip
        if not self._clips:
            raise Unavailable("no clip could be analysed (" + "; ".join(self.clip_notes or ["no clips found"]) + ")")
        return self._clips

    def smile_clip(self) -> AnalysedClip:
        clips = self.clips()
        for name in SMILE_CLIPS:
            if name in clips:
                return clips[name]
        raise Unavailable(f"none of the smiling clips {SMILE_CLIPS} could be analysed")

    def analysis_probabilities(self, clip: AnalysedClip) -> np.ndarray:
        """The analysis DBN's output on the clip's measured FAPs (recomputed, fresh filter)."""
        key = ("p", clip.name)
        if key not in self._memo:
            self._memo[key] = filter_probabilities(clip.measures, self.model(), clip.fps)
        return self._memo[key]


def _dominant(p: np.ndarray) -> int:
    """The expression that rises most above uniform anywhere in the run."""
    return int(np.argmax(np.nanmax(p, axis=0)))


# --------------------------------------------------------------------------------------------
# 1. Temporal course (Figs. 13, 15, 16, 17, 20, 21)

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
    # the synthetic ideal curve first: it needs no data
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

    # real clips
    try:
        clips = ctx.clips()
    except Unavailable as exc:
        s.unavailable(f"real clips: {exc}")
        return s
    grid, table = {}, []
    for name, clip in clips.items():
        p = ctx.analysis_probabilities(clip)
        grid[name] = (p, clip.fps)
        d = _dominant(p)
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
    return s


# --------------------------------------------------------------------------------------------
# 2. Missing features (Fig. 14)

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
    d = _dominant(p_full)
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


# --------------------------------------------------------------------------------------------
# 3. Fidelity (Fig. 23) and 6. bit rate / delay, share the per-clip runs

def _nine_byte(ctx: Context, clip: AnalysedClip):
    key = ("9b", clip.name)
    if key not in ctx._memo:
        p = ctx.analysis_probabilities(clip)
        ctx._memo[key] = nine_byte_fidelity(p, clip.pose_deg, ctx.model(), clip.fps)
    return ctx._memo[key]


def fidelity_section(ctx: Context) -> Section:
    s = Section("3. Fidelity of the reconstructed expression (Fig. 23)")
    clips = ctx.clips()
    rows = []
    for name, clip in clips.items():
        p = ctx.analysis_probabilities(clip)
        received, p_syn, total = _nine_byte(ctx, clip)
        f = fidelity(p, p_syn)
        d = _dominant(p)
        fd = fidelity(p[:, d], p_syn[:, d])
        rows.append([name, clip.n_frames, f.correlation, f.mad, f.max_abs, EXPRESSIONS[d], fd.correlation, fd.mad,
                     float(np.max(np.abs(received - p)))])
    clip = ctx.smile_clip()
    p = ctx.analysis_probabilities(clip)
    _, p_syn, _ = _nine_byte(ctx, clip)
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


@dataclass(frozen=True)
class CoderRun:
    label: str
    delay: int
    results: dict[str, CodingResult]  # clip -> result
    fidelities: dict[str, tuple[float, float]]  # clip -> (corr, MAD)


def _baseline_coders(train: dict[str, np.ndarray]) -> list[tuple[str, str, Callable[[str, np.ndarray], CodingResult]]]:
    """(table label, plot label or "" to leave it off the plot, coder)."""
    def pca_coder(k: int, bits: int):
        def run(name: str, seq: np.ndarray) -> CodingResult:
            others = [v for n, v in train.items() if n != name]
            if not others:
                raise Unavailable("PCA needs at least two clips for leave-one-clip-out training")
            return pca.code(seq, pca.PcaBasis.fit(np.vstack(others), k), bits)
        return run

    return [
        ("MPEG-4 predictive + arithmetic, Q=1, per-frame packets", "PC Q=1", lambda n, s: predictive.code(s, 1, True)),
        ("MPEG-4 predictive + arithmetic, Q=1, one stream", "", lambda n, s: predictive.code(s, 1, False)),
        ("MPEG-4 predictive + arithmetic, Q=4, per-frame packets", "PC Q=4", lambda n, s: predictive.code(s, 4, True)),
        ("MPEG-4 predictive + arithmetic, Q=16, per-frame packets", "PC Q=16", lambda n, s: predictive.code(s, 16, True)),
        ("MPEG-4 DCT 16-frame segments, Q=1", "DCT Q=1", lambda n, s: dct.code(s, 1)),
        ("MPEG-4 DCT 16-frame segments, Q=4", "DCT Q=4", lambda n, s: dct.code(s, 4)),
        ("PCA intraframe, k=10, 8 bits", "PCA k=10×8b", pca_coder(10, 8)),
        ("PCA intraframe, k=6, 8 bits", "PCA k=6×8b", pca_coder(6, 8)),
        ("PCA intraframe, k=3, 6 bits", "PCA k=3×6b", pca_coder(3, 6)),
    ]


def bitrate_section(ctx: Context) -> Section:
    s = Section("6. Bit rate and delay against MPEG-4 FAP coding")
    clips = ctx.clips()
    model = ctx.model()
    seqs = {name: faps_from_measures(c.measures) for name, c in clips.items()}
    table, points = [], []
    for label, short, coder in _baseline_coders(seqs):
        t0 = time.perf_counter()
        results, fids, errs = {}, {}, []
        try:
            for name in clips:
                results[name] = coder(name, seqs[name])
        except Unavailable as exc:
            table.append([label, *(["n/a"] * 8)])
            s.text(f"{label}: not available: {exc}.")
            continue
        for name, clip in clips.items():
            r = results[name]
            p = ctx.analysis_probabilities(clip)
            p_dec = filter_probabilities([measures_from_faps(v) for v in r.decoded], model, clip.fps)
            f = fidelity(p, p_dec)
            fids[name] = (f.correlation, f.mad)
            errs.append(rms_error(seqs[name], r.decoded))
        frames = sum(r.n_frames for r in results.values())
        bpf = sum(r.total_bytes for r in results.values()) / frames
        delay = next(iter(results.values())).delay_frames
        corr = float(np.nanmean([c for c, _ in fids.values()]))
        mad = float(np.nanmean([m for _, m in fids.values()]))
        largest = max(max(r.packet_bytes) for r in results.values())
        packets = "per frame" if all(len(r.packet_bytes) == r.n_frames for r in results.values()) else (
            "per segment" if delay else "per clip")
        table.append([label, bpf, bpf * 8, bpf * 8 * FPS_FOR_RATES / 1000, f"{largest} ({packets})", delay,
                      float(np.nanmean(errs)), corr, mad])
        if short:
            points.append((short, bpf * 8 * FPS_FOR_RATES / 1000, mad, delay))
        log.info("%s: %.1f B/frame (%.1f s)", label, bpf, time.perf_counter() - t0)
    fids9, total, frames = [], 0, 0
    for name, clip in clips.items():
        p = ctx.analysis_probabilities(clip)
        _, p_syn, nbytes = _nine_byte(ctx, clip)
        f = fidelity(p, p_syn)
        fids9.append((f.correlation, f.mad))
        total += nbytes
        frames += clip.n_frames
    bpf9 = total / frames
    table.append(["this system: 9-byte frame (6 probabilities + pose)", bpf9, bpf9 * 8,
                  bpf9 * 8 * FPS_FOR_RATES / 1000, "9 (per frame)", 0, "not comparable (FAPs re-synthesised)",
                  float(np.nanmean([c for c, _ in fids9])), float(np.nanmean([m for _, m in fids9]))])
    points.append(("this system (9 B)", bpf9 * 8 * FPS_FOR_RATES / 1000, float(np.nanmean([m for _, m in fids9])), 0))
    mad9 = float(np.nanmean([m for _, m in fids9]))
    zero_delay = [(r[1], r[0], r[8]) for r in table[:-1] if r[5] == 0 and isinstance(r[8], float) and r[8] <= mad9]
    if zero_delay:
        b, label, m = min(zero_delay)
        verdict = (f"The cheapest zero-delay baseline at least as faithful as this system (MAD ≤ {mad9:.3f}) is "
                   f"'{label}' at {b:.1f} bytes/frame (MAD {m:.3f}) against this system's {bpf9:.0f}.")
    else:
        verdict = f"No zero-delay baseline here reaches this system's fidelity (MAD {mad9:.3f})."
    s.text(f"All {len(clips)} analysed clips ({frames} frames), the {len(CODED_FAPS)} FAPs the analyzer measures "
           f"({', '.join(map(str, CODED_FAPS))}).  Bytes are real: the arithmetic codewords the coders produced "
           "(per-frame presence flags included; no start codes or transport headers — the 9-byte frame has none "
           "either), rates at 30 fps.  Delay = frames the encoder must wait beyond the current one before it can "
           "send the current frame (DCT: the first frame of a 16-frame segment waits for the other 15, i.e. a "
           "16-frame segment).  Fidelity = the analysis DBN run on the decoded FAPs vs on the original FAPs "
           "(for this system: on the FAPs the synthesis end reconstructs from the 9 bytes), mean over clips.  "
           "PCA bases are learned leave-one-clip-out.  Q multiplies each FAP's MPEG-4 quantisation step "
           "(like fap_quant, 1..31).")
    s.table(["coder", "bytes/frame", "bits/frame", "kbit/s @30 fps", "largest packet (bytes)", "delay (frames)",
             "FAP RMS error (FAPU)",
             "fidelity corr", "fidelity MAD"], table)
    s.text(verdict, "")
    s.text("Published anchors: MPEG-4 predictive + arithmetic coding ≈ 2 kbit/s for a face (all FAPs); "
           "DCT mode delay ≥ 16 frames; Lavagetto & Pockaj (2001) ≈ 70 bits/frame.  This system: 72 bits/frame "
           "= 2.16 kbit/s at 30 fps, fixed, with zero delay — its saving is not in bits against a good predictive "
           "coder on the 22 measured FAPs, but in being fixed-size, delay-free and robust (Sections 2 and 4), and "
           "in carrying expression rather than FAP values (the FAPs, including the unmeasured cheeks 41/42, are "
           "re-synthesised).")
    s.figure("Bit rate (log) against fidelity loss (PC = MPEG-4 predictive + arithmetic, per-frame packets); "
             "blue = zero delay, orange = DCT (15 frames), red star = this system.",
             plots.rate_vs_fidelity(ctx.figures / "rate_vs_fidelity.png", points,
                                    "Bit rate vs expression fidelity (all clips)"))
    return s


# --------------------------------------------------------------------------------------------
# 4. Tolerance to FAP errors (Fig. 24) and 5. accuracy: in their own modules

def tolerance_section(ctx: Context) -> Section:
    from lab.evaluation.tolerance import tolerance

    return tolerance(ctx)


def accuracy_section(ctx: Context) -> Section:
    from lab.evaluation.accuracy import accuracy

    return accuracy(ctx)


def fap_fidelity_section(ctx: Context) -> Section:
    from lab.evaluation.fap_fidelity_report import fap_fidelity_section as section

    return section(ctx)


def temporal_section(ctx: Context) -> Section:
    from lab.evaluation.temporal_report import temporal_section as section

    return section(ctx)


EXPERIMENTS: tuple[tuple[str, Callable[[Context], Section]], ...] = (
    ("1. Temporal course of expressions (Figs. 13, 15, 16, 17, 20, 21)", temporal_course),
    ("2. Missing features (Fig. 14)", missing_features),
    ("3. Fidelity of the reconstructed expression (Fig. 23)", fidelity_section),
    ("4. Tolerance to FAP measurement errors (Fig. 24)", tolerance_section),
    ("5. Accuracy on real faces (tcce_dev)", accuracy_section),
    ("6. Bit rate and delay against MPEG-4 FAP coding", bitrate_section),
    ("7. FAP fidelity: measured vs rebuilt FAPs", fap_fidelity_section),
    ("8. Time course: CK+ sequences and video_dev dynamics (Figs. 13, 15)", temporal_section),
)


def run_all(ctx: Context, only: tuple[str, ...] = ()) -> list[Section]:
    sections = []
    for title, fn in EXPERIMENTS:
        if only and not any(title.startswith(o) for o in only):
            continue
        t0 = time.perf_counter()
        try:
            section = fn(ctx)
        except (Unavailable, ModelUnavailable, ClipUnavailable) as exc:
            section = Section(title)
            section.unavailable(str(exc))
        except Exception as exc:  # one broken part must not take the whole report down
            log.exception("%s failed", title)
            section = Section(title)
            section.unavailable(f"{type(exc).__name__}: {exc}")
        log.info("%s: %.1f s", title, time.perf_counter() - t0)
        sections.append(section)
    return sections


def data_note() -> str:
    root = shared_data_root()
    return f"real data: {root}" if root else "real data: ../shared/data is absent (only the demo clip is used)"
