"""What bounds the FAPs a 9-byte session rebuilds: the same clips, other maps from P(Theta) to FAPs.

    python -m lab.evaluation.fidelity_limits CLIP.csv [CLIP.csv ...] [--sets tcce ckplus] [--transitions]

Each CSV is the analyzer's ``--csv`` of one clip (e.g. ``out/experiments/cache/*.csv`` after
``python -m lab.evaluation --only 7.``).  The figure is issue 10's: the median Pearson r over the
moving brow and lip-corner FAPs (`fap_fidelity.GROUPS`, the same "moving" rule) between the
measured FAP and one rebuilt from the probabilities the CSV holds.  Eq. 11 as committed rebuilds
FAP f as P @ d_f, a fixed direction d_f over the six expressions from the synthesis BN; r is blind
to d_f's scale, so only that direction, and P itself, can matter.  The rows change one of them:

* **per clip, least squares on P**: d_f fitted to each clip's own measured FAP (in-sample, 7
  numbers per clip and FAP): a ceiling no fixed map reaches, how much the six numbers carry;
* **P k frames later**: the committed map on P shifted in time, i.e. how much the filter's lag costs;
* **P ** gamma, renormalised**: a monotone sharpening (gamma > 1) or flattening (< 1) of P;
* **the rebuilt FAP bent** (sign(x) |x| ** k): a monotone map after Eq. 11, the issue's "learned
  monotone map" at its simplest (r is blind to scale and offset, not to a bend);
* **Eq. 11's direction on log(P + eps)**: the BN's evidence adds up in log P, so a FAP that grows
  with the evidence could be linear there rather than in P;
* **P chosen per frame to rebuild the frame** (analysis by synthesis): the analyzer could send,
  instead of the filter's posterior, the distribution whose Eq. 11 rebuild is nearest to every FAP
  it measured on that frame (each FAP in units of its largest rebuilt amplitude): a ceiling over
  anything the sender can put in the six numbers for the committed map, and the share of frames on
  which it keeps the expression named (the six numbers' first job); once fitted to every FAP the map
  moves, once to the scored ones alone (what a sender gaming this figure would do: the jaw, the lids
  and the expression named then give way);
* **class means of SETS**: d_f[e] = the mean measured FAP of set photos labelled e (own neutral),
  a direction learned from the data instead of the BN's levels (``--sets``; needs ../shared/data
  and the photo sets' CSVs that `lab.model.build` caches, ``--cache``);
* ``--transitions``: P recomputed from the CSV's FAPs with other temporal links (stay, frame
  weight), the committed Eq. 11 map: a sensitivity on the clips themselves, *not* held out.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lab.evaluation.fap_fidelity import GROUPS, format_table, score_fap
from lab.evaluation.system import nine_byte_round_trip
from lab.evaluation.temporal import CODED_FAPS, measured_faps, probabilities_from_csv
from lab.model.sequences import read_session_csv
from protocol.model import ExpressionFilter, ExpressionModel, FapSynthesizer
from protocol.model.transition import Transition
from protocol.vocabulary import EXPRESSIONS

GROUP = "brows + lip corners"
LEADS = (-2, 2, 4)
GAMMAS = (0.5, 2.0, 4.0)
BENDS = (0.5, 2.0)
LOG_FLOORS = (1e-3, 1e-2)
STAYS = (0.0, 0.5, 0.72, 0.95)
WEIGHTS = (0.05, 0.168, 0.5)
SUM_WEIGHT = 1e3  # the row that holds sum(q) = 1 in `fitted_to_frames`

Rebuild = Callable[[np.ndarray, int, np.ndarray], np.ndarray]  # (P, FAP, measured) -> rebuilt (n,)


class Clip:
    def __init__(self, path: Path, synth: FapSynthesizer):
        self.name = path.stem.split("-")[0]
        # What the far end holds: the CSV's P through the 9-byte frame (quantised as sent).
        sent = probabilities_from_csv(path)
        self.p, _ = nine_byte_round_trip(sent, np.zeros((len(sent), 3)))
        self.values, self.times = read_session_csv(path)
        self.measured = measured_faps(self.values)  # the temporal tool's reading of the same columns
        self.faps = [f for f in GROUPS[GROUP] if f in self.measured and f in synth.fap_numbers]


def median_r(clips: list[Clip], rebuild: Rebuild, p_of: Callable[[Clip], np.ndarray] = lambda c: c.p) -> tuple[float, int]:
    """(median r, moving pairs) over every clip's moving group FAPs."""
    rs = []
    for clip in clips:
        p = p_of(clip)
        for f in clip.faps:
            s = score_fap(f, clip.measured[f], rebuild(p, f, clip.measured[f]))
            if s.moves:
                rs.append(s.r)
    return (float(np.median(rs)) if rs else float("nan")), len(rs)


def committed(synth: FapSynthesizer) -> Rebuild:
    return lambda p, f, _: synth.fap_values_many(p)[:, synth.fap_numbers.index(f)]


def per_clip_least_squares(p: np.ndarray, f: int, measured: np.ndarray) -> np.ndarray:
    ok = np.isfinite(measured)
    x = np.c_[p, np.ones(len(p))]
    beta, *_ = np.linalg.lstsq(x[ok], measured[ok], rcond=None)
    return x @ beta


def shifted(p: np.ndarray, k: int) -> np.ndarray:
    """P from k frames later (k > 0), the ends held."""
    idx = np.clip(np.arange(len(p)) + k, 0, len(p) - 1)
    return p[idx]


def powered(p: np.ndarray, gamma: float) -> np.ndarray:
    q = np.clip(p, 1e-9, 1.0) ** gamma
    return q / q.sum(axis=1, keepdims=True)


def bent(rebuild: Rebuild, k: float) -> Rebuild:
    """``rebuild``'s FAP through sign(x) |x| ** k (monotone; k < 1 lifts small motions)."""
    def out(p: np.ndarray, f: int, measured: np.ndarray) -> np.ndarray:
        x = rebuild(p, f, measured)
        return np.sign(x) * np.abs(x) ** k
    return out


def on_log_p(synth: FapSynthesizer, eps: float) -> Rebuild:
    """Eq. 11's direction d_f applied to log(P + eps) instead of P."""
    g = linear_map(synth)
    return lambda p, f, _: np.log(p + eps) @ g[:, synth.fap_numbers.index(f)]


def linear_map(synth: FapSynthesizer) -> np.ndarray:
    """(6, n_faps), columns in ``synth.fap_numbers`` order: Eq. 11's signed FAP values are P @ this
    (before one-way FAPs are clipped at 0 and amplitudes under the rounding are snapped to 0)."""
    d = synth.describe()
    return np.asarray(d["amplitude"]) @ np.asarray(d["combine"])


def fitted_to_frames(synth: FapSynthesizer, clip: Clip, faps=CODED_FAPS) -> np.ndarray:
    """Per frame, the distribution q whose Eq. 11 rebuild is nearest (least squares) to the FAPs
    measured on it, each of ``faps`` the map moves in units of its largest amplitude; a frame with
    none measured keeps its P.  The simplex constraint as NNLS with a heavily weighted row
    sum(q) = 1 (the standard device: scipy has no simplex-constrained least squares)."""
    from scipy.optimize import nnls

    g = linear_map(synth)
    cols = [synth.fap_numbers.index(f) for f in faps if f in synth.fap_numbers and f in clip.measured]
    cols = [j for j in cols if np.abs(g[:, j]).max() > 0]  # a FAP the map never moves says nothing about q
    unit = np.abs(g[:, cols]).max(axis=0)
    g = g[:, cols] / unit
    m = np.stack([clip.measured[synth.fap_numbers[j]] for j in cols], axis=1)
    one_way = np.asarray(synth.describe()["one_way"])[cols]
    m[:, one_way] = np.maximum(m[:, one_way], 0.0)  # what the map can show of a one-way FAP (NaN stays NaN)
    m /= unit
    out = clip.p.copy()
    for i, row in enumerate(m):
        ok = np.isfinite(row)
        if ok.any():
            a = np.vstack([g[:, ok].T, np.full((1, 6), SUM_WEIGHT)])
            q, _ = nnls(a, np.r_[row[ok], SUM_WEIGHT])
            out[i] = q / q.sum()
    return out


def class_mean_directions(sets: list[str], model: ExpressionModel, cache: Path) -> dict[int, np.ndarray]:
    """FAP number -> (6,) mean signed FAP (the base measure's value) of each expression's photos
    in `sets`, measured against each person's calm photo."""
    from lab.model.datasets import load_set
    from lab.shared_data import shared_data_root

    root = shared_data_root()
    if root is None:
        raise ValueError("--sets needs ../shared/data (the photo sets)")
    tables = [load_set(s, "own", cache, root).table for s in sets]
    out = {}
    for f in GROUPS[GROUP]:
        if str(f) not in model.measure_keys:
            continue
        j = model.measure_keys.index(str(f))
        cols = [(t.values[:, j], np.array(t.labels, dtype=object)) for t in tables]
        out[f] = np.array([np.nanmean(np.concatenate([x[lb == e] for x, lb in cols])) for e in EXPRESSIONS])
    return out


def rows(clips: list[Clip], model: ExpressionModel, sets: list[str], cache: Path) -> list[list[object]]:
    synth = FapSynthesizer(model)
    base = committed(synth)
    out = [["Eq. 11 as committed (the BN's direction)", *median_r(clips, base)],
           ["per clip, least squares on P (in-sample ceiling)", *median_r(clips, per_clip_least_squares)]]
    for k in LEADS:
        out.append([f"committed map, P {k:+d} frames later", *median_r(clips, base, lambda c, k=k: shifted(c.p, k))])
    for g in GAMMAS:
        out.append([f"committed map, P ** {g:g} renormalised", *median_r(clips, base, lambda c, g=g: powered(c.p, g))])
    for k in BENDS:
        out.append([f"committed map, the rebuilt FAP bent: sign |x| ** {k:g}", *median_r(clips, bent(base, k))])
    for eps in LOG_FLOORS:
        out.append([f"Eq. 11's direction on log(P + {eps:g})", *median_r(clips, on_log_p(synth, eps))])
    for what, faps in (("all its FAPs", CODED_FAPS), ("only the scored FAPs", GROUPS[GROUP])):
        fitted = {c.name: nine_byte_round_trip(fitted_to_frames(synth, c, faps), np.zeros((len(c.p), 3)))[0]
                  for c in clips}
        kept = np.mean([np.mean(fitted[c.name].argmax(1) == c.p.argmax(1)) for c in clips])
        out.append([f"P chosen per frame to rebuild {what} (expression named kept on {kept:.0%} of frames)",
                    *median_r(clips, base, lambda c: fitted[c.name])])
    if sets:
        d = class_mean_directions(sets, model, cache)
        out.append([f"class means of {' + '.join(sets)} (own neutral)", *median_r(clips, lambda p, f, _: p @ d[f])])
    return out


def transition_rows(clips: list[Clip], model: ExpressionModel) -> list[list[object]]:
    base = committed(FapSynthesizer(model))
    out = []
    for stay, weight in itertools.product(STAYS, WEIGHTS):
        link = Transition(stay, model.transition.fps, weight)
        refiltered = {c.name: ExpressionFilter(model, transition=link).run(c.values, c.times) for c in clips}
        out.append([f"stay {stay:g}, frame weight {weight:g}", *median_r(clips, base, lambda c: refiltered[c.name])])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.evaluation.fidelity_limits", description=__doc__.splitlines()[0])
    ap.add_argument("csvs", nargs="+", type=Path, help="analyzer --csv of each clip")
    ap.add_argument("--sets", nargs="*", default=[], help="photo sets for the class-mean directions (tcce ckplus yale)")
    ap.add_argument("--cache", type=Path, default=Path("out/model_cache"), help="the photo sets' analyzer CSVs (lab.model.build's)")
    ap.add_argument("--transitions", action="store_true", help="also refilter with other temporal links (not held out)")
    args = ap.parse_args(argv)
    try:
        model = ExpressionModel.load()
        synth = FapSynthesizer(model)
        clips = [Clip(p, synth) for p in args.csvs]
        table = rows(clips, model, args.sets, args.cache) + (transition_rows(clips, model) if args.transitions else [])
    except (OSError, ValueError) as exc:
        print(f"fidelity_limits: error: {exc}", file=sys.stderr)
        return 2
    print(format_table([f"P -> FAP map ({GROUP}, {len(clips)} clips)", "median r", "moving pairs"], table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
