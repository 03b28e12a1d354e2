"""Experiment 6, bit rate and delay against MPEG-4 FAP coding: the standard's predictive and DCT
coders and a PCA coder, each run on the measured FAPs, against this system's 9-byte frame and its
layered (16-byte) stream (`lab.evaluation.residual_report`), each with its FAP fidelity."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from lab.evaluation import dct, pca, plots, predictive
from lab.evaluation.coding import CodingResult, rms_error
from lab.evaluation.context import Context, Unavailable
from lab.evaluation.fap_sequence import CODED_FAPS, faps_from_measures, measures_from_faps
from lab.evaluation.report import Section
from lab.evaluation.residual_report import bitrate_row as layered_row, coded_median_r, rebuilt_sequences
from lab.evaluation.system import fidelity, filter_probabilities

log = logging.getLogger(__name__)

FPS_FOR_RATES = 30.0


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


def _coder_row(ctx: Context, clips: dict, seqs: dict, label: str, coder) -> tuple[list, tuple | None]:
    """One baseline coder over every clip: its table row, and (kbit/s, MAD, delay) for the plot."""
    model = ctx.model()
    results = {name: coder(name, seqs[name]) for name in clips}  # Unavailable: the caller notes it
    fids, errs = [], []
    for name, clip in clips.items():
        r = results[name]
        p_dec = filter_probabilities([measures_from_faps(v) for v in r.decoded], model, clip.fps)
        f = fidelity(ctx.analysis_probabilities(clip), p_dec)
        fids.append((f.correlation, f.mad))
        errs.append(rms_error(seqs[name], r.decoded))
    frames = sum(r.n_frames for r in results.values())
    bpf = sum(r.total_bytes for r in results.values()) / frames
    delay = next(iter(results.values())).delay_frames
    corr = float(np.nanmean([c for c, _ in fids]))
    mad = float(np.nanmean([m for _, m in fids]))
    largest = max(max(r.packet_bytes) for r in results.values())
    packets = "per frame" if all(len(r.packet_bytes) == r.n_frames for r in results.values()) else (
        "per segment" if delay else "per clip")
    row = [label, bpf, bpf * 8, bpf * 8 * FPS_FOR_RATES / 1000, f"{largest} ({packets})", delay,
           float(np.nanmean(errs)), corr, mad, coded_median_r(seqs, {n: r.decoded for n, r in results.items()})]
    return row, (bpf * 8 * FPS_FOR_RATES / 1000, mad, delay)


def _nine_byte_row(ctx: Context, clips: dict) -> tuple[list, float, int]:
    """This system's row: (row, bytes per frame, frames)."""
    fids, total, frames = [], 0, 0
    for clip in clips.values():
        _, p_syn, nbytes = ctx.nine_byte(clip)
        f = fidelity(ctx.analysis_probabilities(clip), p_syn)
        fids.append((f.correlation, f.mad))
        total += nbytes
        frames += clip.n_frames
    bpf = total / frames
    row = ["this system: 9-byte frame (6 probabilities + pose)", bpf, bpf * 8, bpf * 8 * FPS_FOR_RATES / 1000,
           "9 (per frame)", 0, "not comparable (FAPs re-synthesised)",
           float(np.nanmean([c for c, _ in fids])), float(np.nanmean([m for _, m in fids])),
           coded_median_r({n: faps_from_measures(c.measures) for n, c in clips.items()},
                          rebuilt_sequences(ctx, "nine_byte"))]
    return row, bpf, frames


def _verdict(table: list[list], mad9: float, bpf9: float) -> str:
    zero_delay = [(r[1], r[0], r[8]) for r in table if r[5] == 0 and isinstance(r[8], float) and r[8] <= mad9]
    if not zero_delay:
        return f"No zero-delay baseline here reaches this system's fidelity (MAD {mad9:.3f})."
    b, label, m = min(zero_delay)
    return (f"The cheapest zero-delay baseline at least as faithful as this system (MAD ≤ {mad9:.3f}) is "
            f"'{label}' at {b:.1f} bytes/frame (MAD {m:.3f}) against this system's {bpf9:.0f}.")


def bitrate_section(ctx: Context) -> Section:
    s = Section("6. Bit rate and delay against MPEG-4 FAP coding")
    clips = ctx.clips()
    seqs = {name: faps_from_measures(c.measures) for name, c in clips.items()}
    table, points = [], []
    for label, short, coder in _baseline_coders(seqs):
        t0 = time.perf_counter()
        try:
            row, point = _coder_row(ctx, clips, seqs, label, coder)
        except Unavailable as exc:
            table.append([label, *(["n/a"] * 9)])
            s.text(f"{label}: not available: {exc}.")
            continue
        table.append(row)
        if short:
            points.append((short, *point))
        log.info("%s: %.1f B/frame (%.1f s)", label, row[1], time.perf_counter() - t0)
    nine, bpf9, frames = _nine_byte_row(ctx, clips)
    verdict = _verdict(table, nine[8], bpf9)
    table.append(nine)
    points.append(("this system (9 B)", nine[3], nine[8], 0))
    layered, layered_verdict = layered_row(ctx, seqs, table)
    table.append(layered)
    points.append(("layered (16 B)", layered[3], layered[8], 0))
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
             "fidelity corr", "fidelity MAD", "FAP fidelity: median r (moving FAPs)"], table)
    s.text(verdict, "", layered_verdict, "",
           "FAP fidelity = the issue-11 figure for every coder: per (clip, FAP that moves) the correlation of "
           "the measured and the decoded FAP, median over them (section 7's definitions); the layered stream's "
           "is held out (section 9).")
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
