"""Learn the DBN's temporal link and the synthesis gains from labelled expression sequences.

``python -m lab.model.dynamics --labels ../shared/data/ckplus_dev/sequences/labels.tsv [--model DIR] [--out DIR]``

(`lab.model.build --sequence-labels` calls the same `fit_dynamics` after learning the CPTs.)

1. **Transition** (`protocol.model.transition`: the stay probability per frame and the video
   frames' evidence weight).  The paper's promise for the time course (Figs. 13, 15) is that
   P(Theta) *is* the intensity: uniform on the neutral onset, rising with the expression to its
   apex.  Each frame of a CK+ sequence (neutral onset -> apex) gets the target distribution

       q_t = a_t * onehot(label) + (1 - a_t) * uniform,

   with a_t the face's progress from its first frame to its last: the projection of
   x_t - x_1 on x_T - x_1 (FAPU, all measured FAPs), clipped to [0, 1].  The two numbers
   minimise sum_t KL(q_t || P_t), P_t the filter's output (`protocol.model.dbn`, run exactly as
   the analyzer runs it).  KL is a proper scoring rule: where the evidence cannot tell the
   expression, the best P stays hedged rather than jumping to 0.99 and holding there, and
   where it can, P rises as fast as the face does.  Nelder-Mead on (logit stay, logit weight)
   from the best point of a coarse grid (so the fit does not depend on the model's current numbers).
2. **Synthesis gains** (`protocol.model.synthesis`): with the fitted transition, the filter's
   P(Theta) on every sequence frame and the FAPs measured there give, per signed FAP, the
   non-negative least-squares gains of amplitude(k) = g_k (p_c,k - p_n,k) and of its opposite
   variant: Eq. 11's calibration fitted to what the analysis end actually sends.  FAPs with
   fewer than MIN_ROWS measured frames (the cheeks 41/42: never) keep the paper's calibration.

Held out: `leave_one_subject_out` refits both on the other subjects and scores each subject's
sequences (printed by the command; the report's temporal section uses it).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import minimize, nnls
from scipy.stats import kendalltau

from lab.model.data import blendshape_columns
from lab.model.sequences import Sequence
from protocol.facs import MEASURES
from protocol.model.dbn import ExpressionFilter
from protocol.model.model import ExpressionModel
from protocol.model.structure import MEASURE_KEYS
from protocol.model.synthesis import FapSynthesizer
from protocol.model.transition import DEFAULT_FPS, Transition

log = logging.getLogger(__name__)

MIN_ROWS = 50  # measured frames below which a FAP's gain is not fitted
_EPS = 1e-9


def progress(seq: Sequence) -> np.ndarray:
    """(n,) a_t in [0, 1]: how far frame t is on the way from the first frame to the last."""
    x = np.nan_to_num(seq.values - seq.values[0])
    apex = x[-1]
    norm = float(apex @ apex)
    if norm <= 0:
        return np.zeros(len(x))
    return np.clip(x @ apex / norm, 0.0, 1.0)


def targets(seq: Sequence) -> np.ndarray:
    """(n, 6) q_t = a_t onehot(label) + (1 - a_t) uniform."""
    a = progress(seq)
    q = np.outer(1.0 - a, np.full(6, 1.0 / 6))
    q[:, seq.theta] += a
    return q


def filter_output(model: ExpressionModel, seq: Sequence, transition: Transition | None = None) -> np.ndarray:
    """(n, 6) P(Theta_t | e_1..t) as the analyzer computes it, from a fresh filter."""
    estimate = model.own_estimate
    shapes = (None if seq.blendshapes is None or estimate is None
              else blendshape_columns(seq.blendshapes, estimate.blendshapes))
    return ExpressionFilter(model, transition=transition).run(seq.values, seq.timestamps_s, seq.evidence, shapes)


def kl_loss(model: ExpressionModel, seqs: list[Sequence], transition: Transition) -> float:
    """Mean per frame of KL(q_t || P_t) over the sequences."""
    total, n = 0.0, 0
    for seq in seqs:
        q, p = targets(seq), np.clip(filter_output(model, seq, transition), _EPS, 1.0)
        total += float(np.sum(q * (np.log(np.clip(q, _EPS, 1.0)) - np.log(p))))
        n += len(q)
    return total / max(n, 1)


def _logit(x: float) -> float:
    x = min(max(x, 1e-4), 1 - 1e-4)
    return math.log(x / (1 - x))


def _sigmoid(u: float) -> float:
    return 1.0 / (1.0 + math.exp(-u))


# Where Nelder-Mead starts: the best of this grid.  The loss has more than one basin (a fast
# filter that forgets every frame, stay ~0 with a large weight, against a slower one), and a
# local search from the model's current numbers lands in either depending on that start, so
# the build's transition would follow unrelated changes (e.g. of the still weight).
START_STAYS = (0.0, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 0.98)
START_WEIGHTS = (0.05, 0.1, 0.15, 0.2, 0.3, 0.5)


def fit_transition(model: ExpressionModel, seqs: list[Sequence], fps: float = DEFAULT_FPS) -> tuple[Transition, float]:
    """The (stay, frame evidence weight) minimising `kl_loss`; returns it and its loss."""
    if not seqs:
        raise ValueError("no sequences to learn the transition from")

    def make(u) -> Transition:
        return Transition(_sigmoid(u[0]), fps, max(_sigmoid(u[1]), 1e-3))

    def loss(u) -> float:
        return kl_loss(model, seqs, make(u))

    grid = [(_logit(stay), _logit(w)) for stay in START_STAYS for w in START_WEIGHTS]
    u, value = grid_then_local(loss, grid)
    return make(u), value


def grid_then_local(loss, grid) -> tuple[np.ndarray, float]:
    """Nelder-Mead from the best of the `grid` points: (argmin, min) of `loss`."""
    start = min(grid, key=loss)
    result = minimize(loss, np.asarray(start, dtype=float), method="Nelder-Mead",
                      options={"xatol": 1e-3, "fatol": 1e-5, "maxiter": 400})
    return result.x, float(result.fun)


def fit_synthesis_gains(model: ExpressionModel, runs: list[tuple[np.ndarray, np.ndarray]]) -> tuple[dict[str, float], list[str]]:
    """Gains per measure key from (P (n, 6), values (n, n_fap)) pairs; returns them and the keys
    that kept the paper's calibration (too few measured frames)."""
    synth = FapSynthesizer(model.replace(synthesis_gain=None))
    p = np.vstack([r[0] for r in runs])
    x = np.vstack([r[1] for r in runs])
    rise = p @ synth.apex - synth.neutral  # (n, n_fap): p_c - p_n
    gains = dict(zip(MEASURE_KEYS, synth.gain.tolist()))
    kept = []
    for j, key in enumerate(MEASURE_KEYS):
        m = MEASURES[key]
        if m.opposite:
            continue
        opp = f"{key}_"
        cols = [j] + ([MEASURE_KEYS.index(opp)] if opp in MEASURES else [])
        ok = np.isfinite(x[:, j])
        if not m.measured or ok.sum() < MIN_ROWS:
            kept += [MEASURE_KEYS[c] for c in cols]
            continue
        features = rise[ok][:, cols] * np.array([1.0, -1.0][: len(cols)])  # signed FAP = amp(k) - amp(k_)
        g, _ = nnls(features, x[ok, j])
        for c, value in zip(cols, g):
            gains[MEASURE_KEYS[c]] = float(value)
    return gains, kept


@dataclass(frozen=True)
class Fitted:
    model: ExpressionModel
    loss: float
    kept_gains: list[str]


def fit_dynamics(model: ExpressionModel, seqs: list[Sequence], note: str = "") -> Fitted:
    """The model with its transition and synthesis gains learned from `seqs` (provenance noted)."""
    transition, loss = fit_transition(model, seqs)
    with_transition = model.replace(stay=transition.stay, transition_fps=transition.fps,
                                    frame_evidence_weight=transition.evidence_weight)
    runs = [(filter_output(with_transition, s), s.values) for s in seqs]
    gains, kept = fit_synthesis_gains(with_transition, runs)
    subjects = sorted({s.subject for s in seqs})
    source = f"{len(seqs)} sequences of {len(subjects)} subjects{(' (' + note + ')') if note else ''}"
    prov = dict(model.provenance)
    prov["transition"] = (f"lab.model.dynamics: stay {transition.stay:.4f} per frame at {transition.fps:g} fps "
                          f"(time constant {transition.time_constant_s:.3f} s), video-frame evidence weight "
                          f"{transition.evidence_weight:.4f}; minimum of the mean KL(progress target || P) = "
                          f"{loss:.4f} nats/frame on {source}.")
    prov["synthesis"] = (f"lab.model.dynamics: NNLS gains per FAP on the filter's P(Theta) and the measured FAPs "
                         f"of {source}; the paper's calibration (f_max / (p_a - p_n)) for {', '.join(kept) or 'none'}.")
    fitted = with_transition.replace(synthesis_gain=gains, provenance=prov)
    return Fitted(fitted, loss, kept)


# ---- scores ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SequenceScore:
    name: str
    subject: str
    label: str
    first_max: float  # largest probability on the neutral onset (uniform: 1/6)
    apex: str  # the arg max on the apex frame
    apex_p: float  # P(label) on the apex frame
    rise_tau: float  # Kendall tau of P(label) against time (1: it rises on every frame)
    kl: float  # mean KL(q_t || P_t), nats per frame


def score_sequence(model: ExpressionModel, seq: Sequence, p: np.ndarray | None = None) -> SequenceScore:
    """How a filter output `p` (default: the model's filter) follows one sequence."""
    p = filter_output(model, seq) if p is None else p
    own = p[:, seq.theta]
    tau = float(kendalltau(np.arange(len(own)), own).statistic) if np.ptp(own) > 0 else 0.0
    q = targets(seq)
    kl = float(np.mean(np.sum(q * (np.log(np.clip(q, _EPS, 1)) - np.log(np.clip(p, _EPS, 1))), axis=1)))
    return SequenceScore(seq.name, seq.subject, seq.label, float(p[0].max()), model.expressions[int(p[-1].argmax())],
                         float(own[-1]), tau, kl)


def leave_one_subject_out(model: ExpressionModel, seqs: list[Sequence]) -> tuple[list[SequenceScore], list[Transition]]:
    """Each subject's sequences scored by a model whose dynamics were fitted on the others."""
    scores, transitions = [], []
    for subject in sorted({s.subject for s in seqs}):
        fitted = fit_dynamics(model, [s for s in seqs if s.subject != subject]).model
        transitions.append(fitted.transition)
        scores += [score_sequence(fitted, s) for s in seqs if s.subject == subject]
    return scores, transitions


def summary(scores: list[SequenceScore]) -> dict[str, float]:
    return {"sequences": len(scores),
            "frame 1: mean largest P": float(np.mean([s.first_max for s in scores])),
            "apex: arg max = label": float(np.mean([s.apex == s.label for s in scores])),
            "apex: mean P(label)": float(np.mean([s.apex_p for s in scores])),
            "median Kendall tau of P(label) vs time": float(np.median([s.rise_tau for s in scores])),
            "mean KL(target || P) per frame": float(np.mean([s.kl for s in scores]))}


def load_sequences(labels: Path, cache: Path, neutral: str = "session") -> list[Sequence]:
    """The sequences measured against the session's running neutral (what a user's video gets)
    or against the generic face ("generic")."""
    from lab.model.datasets import fap_code_version
    from lab.model.sequences import analyse_sequences, read_sequences

    csvs = analyse_sequences(labels, cache, fap_code_version(), neutral=neutral)
    return read_sequences(csvs, labels, "generic" if neutral == "generic" else "own")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.dynamics", description=__doc__.splitlines()[0])
    ap.add_argument("--labels", type=Path, required=True, help="ckplus_dev/sequences/labels.tsv")
    ap.add_argument("--model", type=Path, default=None, help="model folder to start from (default: the package's)")
    ap.add_argument("--out", type=Path, default=None, help="write the fitted model here (default: report only)")
    ap.add_argument("--cache", type=Path, default=Path("out/sequences"), help="analyzer CSVs of the sequences")
    ap.add_argument("--neutral", choices=("session", "generic"), default="session",
                    help="measure the sequences against the session's running neutral (default, what the "
                         "transition is fitted on) or against the generic face (read by the generic FAP nodes)")
    args = ap.parse_args(argv)
    if args.out is not None and args.neutral != "session":
        ap.error("--out needs --neutral session: the model's one transition is fitted on what a session measures")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from lab.model.data import DataError
    from protocol.model.model import DEFAULT_DIR, ModelError

    try:
        model = ExpressionModel.load(args.model or DEFAULT_DIR)
        seqs = load_sequences(args.labels, args.cache, args.neutral)
    except (DataError, ModelError) as exc:
        print(f"dynamics: error: {exc}", file=sys.stderr)
        return 2
    before = summary([score_sequence(model, s) for s in seqs])
    held, transitions = leave_one_subject_out(model, seqs)
    fitted = fit_dynamics(model, seqs)
    after = summary([score_sequence(fitted.model, s) for s in seqs])
    print(f"{'':42s} {'start model':>12s} {'LOSO fitted':>12s} {'all-fitted (in-sample)':>24s}")
    for key, value in summary(held).items():
        print(f"{key:42s} {before[key]:12.3f} {value:12.3f} {after[key]:24.3f}")
    print("LOSO transitions (stay, weight): " + ", ".join(f"({t.stay:.3f}, {t.evidence_weight:.3f})" for t in transitions))
    t = fitted.model.transition
    print(f"fitted on all: stay {t.stay:.4f} per frame at {t.fps:g} fps (tau {t.time_constant_s:.3f} s), "
          f"frame evidence weight {t.evidence_weight:.4f}")
    if args.out is not None:
        bif, js = fitted.model.save(args.out)
        print(f"wrote {bif} and {js}; fingerprint {fitted.model.fingerprint.hex()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
