"""``python -m lab.model.residual fit|evaluate``: the residual layer's basis, learned on video_dev.

The layer's direct channels (jaw, upper lids, gaze) need no learning; its two component bytes
do (`protocol.model.residual`).  From every video_dev clip, analysed by the shipped analyzer
(`lab.evaluation.clips`, cached) with its recording:

* measured: the analyzer's signed FAPs and its eyeball FAPs per frame;
* rebuilt: what the expression model rebuilds from the recorded probabilities (Eq. 11);
* direct: the direct channels the analyzer's encoder makes of them, as the synthesis end reads them.

Per corrected FAP a least-squares line ``measured - rebuilt ~ mean + gain . direct`` (each clip
weighted equally: one person, one vote), its residual's spread ``scale``, then the two leading
principal directions of the standardised residuals over all FAPs (the same weighting), and the
spread of each coordinate.  ``fit`` writes ``protocol/model/residual_basis.json`` (the model
fingerprint changes with it); ``evaluate`` prints the leave-one-clip-out fidelity (each clip
scored with a basis fitted on the other clips, through the same encoder and decoder the
analyzer and synthesizer run) and the demo clip's, which the fit never sees.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analyzer.residual import ResidualEncoder, signed_faps
from lab.evaluation.clips import AnalysedClip, ClipUnavailable, analyse, clip_name, code_version, real_clips
from lab.evaluation.fap_fidelity import ClipFidelity, clip_fidelity, median_r
from lab.evaluation.fap_sequence import CODED_FAPS
from protocol.model import FapSynthesizer, load_default_model
from protocol.model.model import DEFAULT_DIR, RESIDUAL_NAME
from protocol.model.residual import ResidualBasis, apply_residual, direct_vector
from protocol.recording import read_recording
from protocol.residual import DEFAULT_LAYOUT, EYEBALL_FAPS, layout_channels

log = logging.getLogger(__name__)

COMPONENTS = sum(1 for c in layout_channels(DEFAULT_LAYOUT) if not c.faps)
DIRECT_FAPS = {n for c in layout_channels(DEFAULT_LAYOUT) for n in c.faps}
CORRECTED = tuple(n for n in CODED_FAPS if n not in DIRECT_FAPS)  # the FAPs the components correct
SCORED = tuple(sorted(set(CODED_FAPS) | set(EYEBALL_FAPS)))  # every FAP the analyzer measures


@dataclass(frozen=True)
class ClipData:
    """One clip's frames as the analyzer saw and sent them (every frame, in order)."""

    name: str
    measured: list[dict[int, float | None] | None]  # signed FAPs and eyeball FAPs by number; None: no face
    frames: list  # the recorded `protocol.frame.Frame`s (their 9 bytes are what the fit rebuilds from)


def clip_data(clip: AnalysedClip) -> ClipData:
    if clip.recording is None or not clip.recording.is_file():
        raise ClipUnavailable(f"{clip.name}: no recording to learn from")
    frames = read_recording(clip.recording).frames
    if len(frames) < clip.n_frames or any(f.residual is None for f in frames[:clip.n_frames]):
        raise ClipUnavailable(f"{clip.name}: the recording is not a layered session of the CSV's frames")
    measured = []
    for t, m in enumerate(clip.measures):
        eyes = None if clip.eyeballs is None else {n: (None if np.isnan(v) else float(v))
                                                  for n, v in zip(EYEBALL_FAPS, clip.eyeballs[t])}
        measured.append(signed_faps(m, eyes))
    return ClipData(clip.name, measured, frames[:clip.n_frames])


def _rows(data: ClipData, synth: FapSynthesizer):
    """(direct (n, d), rebuilt (n, f), measured (n, f) NaN = missing) over CORRECTED."""
    encoder = ResidualEncoder(FapSynthesizer(synth.model.replace(residual=None)), DEFAULT_LAYOUT)
    direct, rebuilt, measured = [], [], []
    for faps, frame in zip(data.measured, data.frames):
        sent = encoder.encode(faps, frame.encode()[:9])  # every frame: the encoder holds the gaze across them
        if faps is None:
            continue
        r = synth.fap_values(np.asarray(frame.probabilities))
        values = [v for c, v in zip(layout_channels(sent.layout), sent.values) if c.faps]
        direct.append(direct_vector(DEFAULT_LAYOUT, values, r))
        rebuilt.append([r.get(n, 0.0) for n in CORRECTED])
        measured.append([np.nan if faps.get(n) is None else faps[n] for n in CORRECTED])
    return np.array(direct), np.array(rebuilt), np.array(measured, dtype=float)


def fit_basis(clips: list[ClipData], synth: FapSynthesizer, provenance: str = "") -> ResidualBasis:
    """The basis from these clips (see the module docstring)."""
    parts = [_rows(c, synth) for c in clips]
    weight = np.concatenate([np.full(len(p[0]), 1.0 / len(p[0])) for p in parts])
    x = np.vstack([p[0] for p in parts])
    y = np.vstack([p[2] - p[1] for p in parts])
    design = np.c_[np.ones(len(x)), x]
    mean, gain, scale = np.zeros(y.shape[1]), np.zeros((y.shape[1], x.shape[1])), np.ones(y.shape[1])
    z = np.full_like(y, np.nan)
    for j in range(y.shape[1]):
        seen = np.isfinite(y[:, j])
        sw = np.sqrt(weight[seen])[:, None]
        beta = np.linalg.lstsq(design[seen] * sw, y[seen, j] * sw[:, 0], rcond=None)[0]
        mean[j], gain[j] = beta[0], beta[1:]
        e = y[seen, j] - design[seen] @ beta
        scale[j] = max(float(np.sqrt(np.average(e ** 2, weights=weight[seen]))), 1e-6)
        z[seen, j] = e / scale[j]
    full = np.isfinite(z).all(axis=1)
    _, _, vt = np.linalg.svd(z[full] * np.sqrt(weight[full])[:, None], full_matrices=False)
    w = vt[:COMPONENTS].T
    w *= np.sign(w[np.argmax(np.abs(w), axis=0), range(COMPONENTS)])  # a fixed sign per column
    coords = z[full] @ w
    spread = np.sqrt(np.average(coords ** 2, axis=0, weights=weight[full]))
    return ResidualBasis(DEFAULT_LAYOUT, CORRECTED, mean, scale, gain, w, spread, provenance)


def replay_clip(data: ClipData, synth: FapSynthesizer, layered: bool = True) -> dict[int, np.ndarray]:
    """What the synthesis end rebuilds for this clip when the analyzer encodes it with
    ``synth``'s model (and its basis): the shipped encoder and decoder, without the sockets.
    ``layered=False``: a 9-byte session (the expression model alone)."""
    encoder = ResidualEncoder(synth, DEFAULT_LAYOUT)
    rows = []
    for faps, frame in zip(data.measured, data.frames):
        rebuilt = synth.fap_values(np.asarray(frame.probabilities))
        if layered:
            rebuilt = apply_residual(rebuilt, encoder.encode(faps, frame.encode()[:9]), synth.model.residual)
        rows.append(rebuilt)
    return {n: np.array([r.get(n, 0.0) for r in rows]) for n in SCORED}


def measured_faps(data: ClipData) -> dict[int, np.ndarray]:
    """The analyzer's FAPs of the clip by number, (frames,) each, NaN where not measured."""
    return {n: np.array([np.nan if f is None or f.get(n) is None else f[n] for f in data.measured]) for n in SCORED}


def score(data: ClipData, synth: FapSynthesizer, layered: bool = True) -> ClipFidelity:
    return clip_fidelity(data.name, measured_faps(data), replay_clip(data, synth, layered))


def load_clips(cache: Path, max_frames: int) -> dict[str, ClipData]:
    version = code_version()
    out = {}
    for path in real_clips():
        name = clip_name(path)
        try:
            out[name] = clip_data(analyse(path, cache, max_frames, version))
        except ClipUnavailable as exc:
            log.warning("%s", exc)
    return out


@dataclass(frozen=True)
class HeldOut:
    """One clip three ways, each the FAPs (by number, (frames,) each) the synthesis end rebuilds:
    a 9-byte session, the direct channels alone (no basis), and the whole layer with a basis
    the clip was not in; ``measured``: the analyzer's."""

    name: str
    measured: dict[int, np.ndarray]
    nine_byte_faps: dict[int, np.ndarray]
    direct_faps: dict[int, np.ndarray]
    layered_faps: dict[int, np.ndarray]

    def scores(self, way: str) -> ClipFidelity:
        return clip_fidelity(self.name, self.measured, getattr(self, f"{way}_faps"))

    @property
    def nine_byte(self) -> ClipFidelity:
        return self.scores("nine_byte")

    @property
    def direct_only(self) -> ClipFidelity:
        return self.scores("direct")

    @property
    def layered(self) -> ClipFidelity:
        return self.scores("layered")


def leave_one_out(clips: dict[str, ClipData], model=None) -> list[HeldOut]:
    """Each video_dev clip with a basis fitted on the other video_dev clips; the demo clip with one
    fitted on all of them (it is never in a fit)."""
    model = (model or load_default_model()).replace(residual=None)
    base = FapSynthesizer(model)
    train = {n: c for n, c in clips.items() if n != "demo"}
    out = []
    for name, data in clips.items():
        basis = fit_basis([c for n, c in train.items() if n != name], base)
        out.append(HeldOut(name, measured_faps(data), replay_clip(data, base, layered=False), replay_clip(data, base),
                           replay_clip(data, FapSynthesizer(model.replace(residual=basis)))))
    return out


def held_out_rows(results: list[HeldOut]) -> tuple[list[str], list[list[object]]]:
    """(header, rows): per clip and pooled, the median r over the moving FAPs for each way, and
    for the whole layer the r of FAP 3 and the medians of 19/20 and of the gaze 23-26."""
    header = ["clip", "moving FAPs", "median r, 9 bytes", "median r, direct only", "median r, layered",
              "r FAP 3", "median r 19/20", "median r 23-26"]
    groups = [(r.nine_byte.name, [r]) for r in results]
    groups += [("video_dev (held out)", [r for r in results if r.layered.name != "demo"]), ("all clips", results)]
    rows = []
    for label, members in groups:
        ways = [[s for r in members for s in getattr(r, way).moving()] for way in ("nine_byte", "direct_only", "layered")]
        layered = ways[2]
        rows.append([label, len(layered), *(median_r(w) for w in ways), median_r([s for s in layered if s.fap == 3]),
                     median_r([s for s in layered if s.fap in (19, 20)]),
                     median_r([s for s in layered if s.fap in EYEBALL_FAPS])])
    return header, rows


def _print(header, rows) -> None:
    from lab.evaluation.fap_fidelity import format_table
    print(format_table(header, rows))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.residual", description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=["fit", "evaluate"])
    ap.add_argument("--cache", type=Path, default=Path("out/experiments/cache"), help="the clip analysis cache")
    ap.add_argument("--max-frames", type=int, default=360)
    ap.add_argument("--out", type=Path, default=DEFAULT_DIR, help="where fit writes the model (default: the package)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    clips = load_clips(args.cache, args.max_frames)
    train = [c for n, c in clips.items() if n != "demo"]
    if len(train) < 3:
        print("lab.model.residual: error: fewer than 3 video_dev clips could be analysed (is ../shared/data there?)",
              file=sys.stderr)
        return 2
    model = load_default_model().replace(residual=None)
    if args.command == "evaluate":
        _print(*held_out_rows(leave_one_out(clips, model)))
        return 0
    frames = sum(len(c.frames) for c in train)
    basis = fit_basis(train, FapSynthesizer(model), provenance=(
        f"python -m lab.model.residual fit: {len(train)} video_dev clips ({', '.join(c.name for c in train)}), "
        f"{frames} frames with a face, each clip weighted equally; expression model without a basis "
        f"{model.fingerprint.hex()[:12]}"))
    path = args.out / RESIDUAL_NAME  # the model pair itself stays as it is
    path.write_text(json.dumps(basis.json_object(), sort_keys=True, indent=1) + "\n", encoding="ascii")
    print(f"wrote {path}; model fingerprint {model.replace(residual=basis).fingerprint.hex()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
