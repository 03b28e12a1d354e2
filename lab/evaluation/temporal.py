"""How the six probabilities move in time on real clips: jumps, flips, saturation, a calm start.

    python -m lab.evaluation.temporal CLIP.csv [CLIP.csv ...] [--model DIR] [--as-sent] [--fidelity]

Each CSV is the analyzer's ``--csv`` of one clip.  By default P(Theta) is recomputed from its
measured FAPs by a fresh filter of the model (``--model DIR``, default the package's), at the
CSV's timestamps, exactly as the analyzer would; ``--as-sent`` takes the probabilities the
CSV holds instead (what that analyzer run sent).  Per clip:

* **switches/s (arg max)**: changes of the arg max of the six per second of clip;
* **switches/s (shown)**: the same for the expression a viewer would name, "neutral" while the
  largest probability is <= CALM_MAX (0.35, the project's "reads as neutral"), else the arg max;
* **p99 |dp|**: 99th percentile over frames of the largest frame-to-frame change of any probability;
* **share >= 0.99**: frames whose largest probability is at least 0.99;
* **first 0.5 s**: the largest probability over the first half second (<= 0.35: reads as neutral).

``--fidelity`` adds the FAP-fidelity table (`lab.evaluation.fap_fidelity`) with the rebuilt
FAPs computed in-process: P -> the 9-byte frame -> `FapSynthesizer` (what ``synthesizer
replay --csv`` writes, without rendering).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lab.evaluation.fap_fidelity import clip_fidelity, format_table, summary_rows
from lab.evaluation.fap_sequence import CODED_FAPS
from lab.model.sequences import read_session_csv
from protocol.model.structure import MEASURE_KEYS
from protocol.vocabulary import EXPRESSIONS

CALM_MAX = 0.35
HEADER = ["clip", "frames", "switches/s (arg max)", "switches/s (shown)", "p99 |dp|", "share >= 0.99", "first 0.5 s: max P"]


def shown(p: np.ndarray) -> np.ndarray:
    """(n,) the expression a viewer would name per frame: -1 neutral (largest P <= CALM_MAX), else the arg max."""
    return np.where(p.max(axis=1) <= CALM_MAX, -1, p.argmax(axis=1))


def dynamics_row(name: str, p: np.ndarray, timestamps_s: np.ndarray) -> list[object]:
    duration = max(float(timestamps_s[-1] - timestamps_s[0]), 1e-9) if len(p) > 1 else float("nan")
    arg = p.argmax(axis=1)
    lab = shown(p)
    dp = np.abs(np.diff(p, axis=0)).max(axis=1) if len(p) > 1 else np.zeros(1)
    first = p[timestamps_s - timestamps_s[0] < 0.5]
    return [name, len(p), float(np.sum(arg[1:] != arg[:-1]) / duration), float(np.sum(lab[1:] != lab[:-1]) / duration),
            float(np.quantile(dp, 0.99)), float(np.mean(p.max(axis=1) >= 0.99)), float(first.max())]


def pooled_row(rows: list[list[object]], label: str = "mean over clips") -> list[object]:
    cols = np.array([r[2:] for r in rows], dtype=float)
    return [label, int(sum(r[1] for r in rows)), *np.mean(cols, axis=0).tolist()]


def probabilities_from_csv(path: Path) -> np.ndarray:
    import csv

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    cols = [f"p_{e}" for e in EXPRESSIONS]
    if not rows or any(c not in rows[0] for c in cols) or any(r[cols[0]] == "" for r in rows):
        raise ValueError(f"{path}: no probabilities in the CSV (an analyzer run with the model writes them)")
    return np.array([[float(r[c]) for c in cols] for r in rows])


def rebuilt_faps(p: np.ndarray, model) -> dict[int, np.ndarray]:
    """The synthesis end's signed FAPs from P(Theta), through the real 9-byte frame."""
    from lab.evaluation.system import nine_byte_round_trip
    from protocol.model import FapSynthesizer

    received, _ = nine_byte_round_trip(p, np.zeros((len(p), 3)))
    synth = FapSynthesizer(model)
    values = synth.fap_values_many(received)
    return {n: values[:, synth.fap_numbers.index(n)] for n in synth.fap_numbers}


def measured_faps(values: np.ndarray) -> dict[int, np.ndarray]:
    return {n: values[:, MEASURE_KEYS.index(str(n))] for n in CODED_FAPS}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.evaluation.temporal", description=__doc__.splitlines()[0])
    ap.add_argument("csvs", nargs="+", type=Path, help="analyzer --csv of each clip")
    ap.add_argument("--model", type=Path, default=None, help="model folder (default: the package's)")
    ap.add_argument("--as-sent", action="store_true", help="use the CSV's probabilities instead of recomputing them")
    ap.add_argument("--fidelity", action="store_true", help="also the FAP-fidelity table (rebuilt in-process)")
    args = ap.parse_args(argv)
    from lab.model.data import DataError
    from protocol.model import ExpressionFilter
    from protocol.model.model import DEFAULT_DIR, ExpressionModel, ModelError

    try:
        model = ExpressionModel.load(args.model or DEFAULT_DIR)
        rows, fids = [], []
        for path in args.csvs:
            values, times = read_session_csv(path)
            p = probabilities_from_csv(path) if args.as_sent else ExpressionFilter(model).run(values, times)
            rows.append(dynamics_row(path.stem, p, times))
            if args.fidelity:
                fids.append(clip_fidelity(path.stem, measured_faps(values), rebuilt_faps(p, model)))
    except (DataError, ModelError, ValueError) as exc:
        print(f"temporal: error: {exc}", file=sys.stderr)
        return 2
    print(format_table(HEADER, rows + [pooled_row(rows)]))
    if fids:
        print()
        print(format_table(*summary_rows(fids)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
