"""Research, not shipped: video frames read by the BN and the own stills' direct reading.

    python -m lab.model.direct_video [--labels ../shared/data/ckplus_dev/sequences/labels.tsv] [CLIP.csv ...]

The model reads a still by the BN and its direct reading (`protocol.model.direct_reading`); a video
frame by the BN alone.  This fits, on the CK+ sequences and by the dynamics' criterion (mean KL from
the progress target, `lab.model.dynamics`), the stay, the BN's frame weight and the reading's frame
exponent together, against the two the model has (the reading's exponent held at 0), in-sample and
leave-one-subject-out; with clip CSVs (``out/experiments/cache/*.csv`` after ``python -m
lab.evaluation --only 7.``) also the brow and lip-corner median r of what a 9-byte session rebuilds
(`lab.evaluation.fidelity_limits`).  The filter here is `ExpressionFilter`'s step written again with
the third weight it does not have (`test_direct_video` checks the two agree without it).  Figures:
lab/model/README.md ("The BN times a regression").
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from lab.model.dynamics import START_STAYS, START_WEIGHTS, _logit, _sigmoid, targets
from protocol.model.model import ExpressionModel

START_EXPONENTS = (0.05, 0.2, 0.5)


def frame_readings(model: ExpressionModel, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(log L_BN, log direct evidence, face?) per frame of (n, n_fap) FAPs, each row's log shifted to max 0."""
    lik = model.likelihood_many(values, "own")
    log_bn = np.log(np.clip(lik / np.clip(lik.max(axis=1, keepdims=True), 1e-300, None), 1e-300, None))
    e = model.direct_reading.log_evidence(values)
    return log_bn, e - e.max(axis=1, keepdims=True), ~np.all(np.isnan(values), axis=1)


def run(readings, times_s: np.ndarray, fps: float, stay: float, weight: float, exponent: float) -> np.ndarray:
    """(n, 6) P(Theta_t | e_1..t): stay-or-relax over the real interval, then L_BN ** weight * E ** exponent."""
    log_bn, log_e, face = readings
    uniform = np.full(6, 1.0 / 6.0)
    post, last, out = uniform.copy(), None, np.empty((len(log_bn), 6))
    for t in range(len(log_bn)):
        dt = 1.0 / fps if last is None else max(float(times_s[t]) - last, 0.0)
        last = float(times_s[t])
        s = stay ** (dt * fps)
        post = s * post + (1.0 - s) * uniform
        if face[t]:
            z = weight * log_bn[t] + exponent * log_e[t]
            post = np.exp(z - z.max()) * post
            post /= post.sum()
        out[t] = post
    return out


class Fit:
    """The sequences' readings, and the three weights fitted on any subset of them."""

    def __init__(self, model: ExpressionModel, seqs):
        self.model, self.seqs = model, seqs
        self.readings = [frame_readings(model, s.values) for s in seqs]
        self.targets = [targets(s) for s in seqs]

    def output(self, i: int, params) -> np.ndarray:
        return run(self.readings[i], self.seqs[i].timestamps_s, self.model.transition.fps, *params)

    def kl(self, params, idx) -> float:
        total, n = 0.0, 0
        for i in idx:
            q, p = self.targets[i], np.clip(self.output(i, params), 1e-12, 1.0)
            total += float(np.sum(q * (np.log(np.clip(q, 1e-12, 1.0)) - np.log(p))))
            n += len(q)
        return total / max(n, 1)

    def fit(self, idx, direct: bool, held: tuple[float, float] | None = None) -> tuple[tuple[float, float, float], float]:
        """(stay, frame weight, exponent) minimising the KL on `idx`; ``held``: (stay, weight) fixed, the exponent alone free."""
        def make(u):
            stay, weight = held if held is not None else (_sigmoid(u[0]), max(_sigmoid(u[1]), 1e-3))
            return stay, weight, math.exp(u[2]) if direct else 0.0
        loss = lambda u: self.kl(make(u), idx)  # noqa: E731
        grid = [(_logit(s), _logit(w), math.log(b)) for s in (START_STAYS if held is None else (0.5,))
                for w in (START_WEIGHTS if held is None else (0.5,)) for b in (START_EXPONENTS if direct else (1.0,))]
        res = minimize(loss, np.asarray(min(grid, key=loss)), method="Nelder-Mead",
                       options={"xatol": 1e-3, "fatol": 1e-5, "maxiter": 300})
        return make(res.x), float(res.fun)

    def apex_hits(self, params, idx) -> int:
        return sum(int(self.output(i, params)[-1].argmax() == self.seqs[i].theta) for i in idx)


def report(f: Fit, clips: list[Path]) -> list[str]:
    from lab.evaluation.fidelity_limits import Clip, committed, median_r
    from lab.evaluation.system import nine_byte_round_trip
    from protocol.model import FapSynthesizer

    synth = FapSynthesizer(f.model)
    read = [Clip(c, synth) for c in clips]
    every, out = list(range(len(f.seqs))), []
    held = (f.model.transition.stay, f.model.transition.evidence_weight)
    for name, direct, hold in (("BN alone", False, None), ("BN and direct reading", True, None),
                               ("the BN's stay and weight held, the exponent fitted", True, held)):
        params, loss = f.fit(every, direct, hold)
        hits, kl_n = 0, []
        for subject in sorted({s.subject for s in f.seqs}):
            test = [i for i in every if f.seqs[i].subject == subject]
            p, _ = f.fit([i for i in every if i not in test], direct, hold)
            hits += f.apex_hits(p, test)
            kl_n.append((f.kl(p, test), sum(len(f.targets[i]) for i in test)))
        line = (f"{name}: (stay, frame weight, exponent) "
                f"{tuple(round(x, 4) for x in params)}; in-sample KL {loss:.3f}, apex {f.apex_hits(params, every)}/"
                f"{len(every)}; LOSO KL {sum(k * n for k, n in kl_n) / sum(n for _, n in kl_n):.3f}, apex {hits}/{len(every)}")
        if read:
            def sent(c, params=params):
                p = run(frame_readings(f.model, c.values), c.times, f.model.transition.fps, *params)
                return nine_byte_round_trip(p, np.zeros((len(p), 3)))[0]
            r, pairs = median_r(read, committed(synth), sent)
            line += f"; clips: brows + lip corners median r {r:.3f} ({pairs} moving pairs)"
        out.append(line)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.model.direct_video", description=__doc__.splitlines()[0])
    ap.add_argument("clips", nargs="*", type=Path, help="analyzer CSVs of clips (the fidelity column)")
    ap.add_argument("--labels", type=Path, default=Path("../shared/data/ckplus_dev/sequences/labels.tsv"))
    ap.add_argument("--cache", type=Path, default=Path("out/sequences"))
    args = ap.parse_args(argv)
    from lab.model.data import DataError
    from lab.model.dynamics import load_sequences
    from protocol.model import load_default_model

    if not args.labels.is_file():
        print(f"direct_video: no sequence labels at {args.labels} (../shared/data)", file=sys.stderr)
        return 2
    model = load_default_model()
    if model.direct_reading is None:
        print("direct_video: the model has no direct reading", file=sys.stderr)
        return 2
    try:
        print("\n".join(report(Fit(model, load_sequences(args.labels, args.cache)), args.clips)))
    except (DataError, OSError) as exc:
        print(f"direct_video: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
