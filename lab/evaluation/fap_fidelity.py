"""FAP fidelity: the FAP measured at the analysis end against the FAP rebuilt at the synthesis end.

    python -m lab.evaluation.fap_fidelity MEASURED.csv REBUILT.csv [MEASURED.csv REBUILT.csv ...]

MEASURED.csv is the analyzer's ``--csv`` (signed FAP values in FAPU, columns ``fap_<n>``; an
empty cell = not measured), REBUILT.csv the synthesizer's ``replay REC --csv`` of the recording
the same analyzer run wrote (``--record REC``): one row per recorded frame, in order, so row k
of one is row k of the other.  Per clip and FAP it reports:

* **r**: the Pearson correlation over the frames where the FAP was measured.  If the rebuilt FAP
  stays constant while the measured one moves, r is undefined; it counts as **0** (the avatar did
  not follow the face), never as "no data".
* **RMSE** in FAPU over the same frames (amplitude as well as shape).

Only FAPs that **move** in a clip are summarised (a FAP at rest has nothing to follow; its r
is noise).  A FAP moves when its measured range, taken robustly as the 5th..95th percentile
span, is at least ``MIN_RANGE_FAPU`` (30 FAPU: 3% of the FAP's face distance, a small but
visible motion, e.g. a brow lift of about 1.5 mm on an adult face) **and** at least
``NOISE_FACTOR`` (5) times the frame-to-frame jitter.  The jitter is the robust standard
deviation of the first differences, 1.4826 MAD(diff) / sqrt(2): white measurement noise of
standard deviation s gives s, while a slow expression barely moves the median difference.
Percentiles rather than the min/max, so a single tracking glitch cannot make a FAP "move".

Summaries: the median r over the moving FAPs of each clip and over all (clip, FAP) pairs, and
the same over the named groups `GROUPS` (brows + lip corners, jaw, eyelids); a group's median
uses its moving FAPs only (the count is reported, so an empty group says so).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MIN_RANGE_FAPU = 30.0
NOISE_FACTOR = 5.0
# Named groups of MPEG-4 FAP numbers (the "brows + lip corners", jaw, eyelids). FAPs a
# clip does not carry (e.g. 33/34 while the analyzer does not measure them) are simply absent.
GROUPS: dict[str, tuple[int, ...]] = {
    "brows + lip corners": (31, 32, 33, 34, 35, 36, 53, 54, 59, 60),
    "jaw": (3,),
    "eyelids": (19, 20),
}


class FidelityError(ValueError):
    """The two tables cannot be compared (missing file or columns, different frame counts)."""


@dataclass(frozen=True)
class FapScore:
    fap: int
    frames: int  # frames with a measured value
    range_fapu: float  # measured 5th..95th percentile span
    noise_fapu: float  # measured frame-to-frame jitter (robust sd)
    moves: bool
    r: float  # Pearson measured vs rebuilt (0 if the rebuilt one is constant; NaN if < 3 frames)
    rmse_fapu: float


@dataclass(frozen=True)
class ClipFidelity:
    name: str
    scores: tuple[FapScore, ...]

    def moving(self, faps: Iterable[int] | None = None) -> list[FapScore]:
        wanted = None if faps is None else set(faps)
        return [s for s in self.scores if s.moves and (wanted is None or s.fap in wanted)]


def jitter(x: np.ndarray) -> float:
    """Robust sd of frame-to-frame noise: 1.4826 MAD of the first differences / sqrt(2)."""
    d = np.diff(x)
    if len(d) < 2:
        return float("nan")
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def score_fap(fap: int, measured: np.ndarray, rebuilt: np.ndarray) -> FapScore:
    """One FAP over one clip: `measured` (n,) with NaN = not measured, `rebuilt` (n,)."""
    measured, rebuilt = np.asarray(measured, float), np.asarray(rebuilt, float)
    ok = np.isfinite(measured) & np.isfinite(rebuilt)
    m, b = measured[ok], rebuilt[ok]
    if len(m) < 3:
        return FapScore(fap, len(m), float("nan"), float("nan"), False, float("nan"), float("nan"))
    span = float(np.quantile(m, 0.95) - np.quantile(m, 0.05))
    noise = jitter(m)
    moves = span >= MIN_RANGE_FAPU and span >= NOISE_FACTOR * noise
    if m.std() < 1e-9:
        r = float("nan")
    elif b.std() < 1e-9:
        r = 0.0  # the face moved, the avatar did not
    else:
        r = float(np.corrcoef(m, b)[0, 1])
    return FapScore(fap, len(m), span, noise, moves, r, float(np.sqrt(np.mean((m - b) ** 2))))


def clip_fidelity(name: str, measured: Mapping[int, np.ndarray], rebuilt: Mapping[int, np.ndarray]) -> ClipFidelity:
    """Score every FAP both tables carry. Arrays per FAP number, (n,) each, the same n."""
    faps = sorted(set(measured) & set(rebuilt))
    lengths = {len(measured[f]) for f in faps} | {len(rebuilt[f]) for f in faps}
    if len(lengths) > 1:
        raise FidelityError(f"{name}: measured and rebuilt FAPs cover different numbers of frames {sorted(lengths)}")
    return ClipFidelity(name, tuple(score_fap(f, measured[f], rebuilt[f]) for f in faps))


def median_r(scores: Sequence[FapScore]) -> float:
    rs = [s.r for s in scores if math.isfinite(s.r)]
    return float(np.median(rs)) if rs else float("nan")


def summary_rows(clips: Sequence[ClipFidelity]) -> tuple[list[str], list[list[object]]]:
    """(header, rows): per clip and overall, the median r over moving FAPs and over each group,
    with the number of moving FAPs behind each median, and the median RMSE of the moving FAPs."""
    header = ["clip", "moving FAPs", "median r (moving)", "median RMSE (FAPU)"]
    for g in GROUPS:
        header += [f"median r, {g}", "n"]
    rows = []
    for label, scores in [(c.name, c.moving()) for c in clips] + [("all clips", [s for c in clips for s in c.moving()])]:
        rmse = [s.rmse_fapu for s in scores]
        row: list[object] = [label, len(scores), median_r(scores), float(np.median(rmse)) if rmse else float("nan")]
        for faps in GROUPS.values():
            group = [s for s in scores if s.fap in faps]
            row += [median_r(group), len(group)]
        rows.append(row)
    return header, rows


def per_fap_rows(clips: Sequence[ClipFidelity]) -> tuple[list[str], list[list[object]]]:
    """(header, rows): one row per clip and FAP that moves."""
    header = ["clip", "FAP", "frames", "range (FAPU)", "jitter (FAPU)", "r", "RMSE (FAPU)"]
    rows = [[c.name, s.fap, s.frames, s.range_fapu, s.noise_fapu, s.r, s.rmse_fapu] for c in clips for s in c.moving()]
    return header, rows


# ---- the two CSVs ------------------------------------------------------------------------------

def _read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            return list(reader.fieldnames or []), rows
    except OSError as exc:
        raise FidelityError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _fap_columns(path: Path, columns: Sequence[str]) -> dict[int, str]:
    """FAP number -> column for the signed ``fap_<n>`` columns (not the opposite ``fap_<n>_``)."""
    out = {int(c[4:]): c for c in columns if c.startswith("fap_") and c[4:].isdigit()}
    if not out:
        raise FidelityError(f"{path}: no fap_<n> columns (is it an analyzer --csv or a replay --csv?)")
    return out


def _value(cell: str) -> float:
    try:
        v = float(cell)
    except (TypeError, ValueError):
        return float("nan")
    return v if math.isfinite(v) else float("nan")


def read_fap_table(path: Path | str) -> dict[int, np.ndarray]:
    """Signed FAP values by FAP number, one per row (NaN = empty cell), from either CSV."""
    path = Path(path)
    columns, rows = _read(path)
    if not rows:
        raise FidelityError(f"{path}: no frames")
    return {fap: np.array([_value(r.get(col, "")) for r in rows]) for fap, col in _fap_columns(path, columns).items()}


def compare_files(name: str, measured_csv: Path | str, rebuilt_csv: Path | str) -> ClipFidelity:
    measured, rebuilt = read_fap_table(measured_csv), read_fap_table(rebuilt_csv)
    n_m, n_r = len(next(iter(measured.values()))), len(next(iter(rebuilt.values())))
    if n_m != n_r:
        raise FidelityError(f"{name}: {measured_csv} has {n_m} frames, {rebuilt_csv} {n_r}: not the same run "
                            "(replay the recording written by the analyzer run that wrote the CSV)")
    return clip_fidelity(name, measured, rebuilt)


def format_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    def cell(v: object) -> str:
        if isinstance(v, float):
            return "n/a" if math.isnan(v) else f"{v:.3f}" if abs(v) < 100 else f"{v:.0f}"
        return str(v)

    table = [list(header)] + [[cell(v) for v in row] for row in rows]
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in table)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.evaluation.fap_fidelity",
                                 description="Per FAP and clip: correlation and RMSE of the measured (analyzer --csv) "
                                             "and the rebuilt (synthesizer replay --csv) FAPs.")
    ap.add_argument("pairs", nargs="+", metavar="CSV", help="MEASURED.csv REBUILT.csv, repeated for several clips")
    ap.add_argument("--names", nargs="*", default=None, help="a name per pair (default: the measured CSV's stem)")
    ap.add_argument("--per-fap", action="store_true", help="also print one row per clip and moving FAP")
    args = ap.parse_args(argv)
    if len(args.pairs) % 2:
        ap.error("CSV files come in pairs: MEASURED.csv REBUILT.csv")
    pairs = list(zip(args.pairs[0::2], args.pairs[1::2]))
    names = args.names or [Path(m).stem for m, _ in pairs]
    if len(names) != len(pairs):
        ap.error(f"{len(names)} names for {len(pairs)} pairs")
    try:
        clips = [compare_files(n, m, r) for n, (m, r) in zip(names, pairs)]
    except FidelityError as exc:
        print(f"fap_fidelity: error: {exc}", file=sys.stderr)
        return 2
    if args.per_fap:
        print(format_table(*per_fap_rows(clips)), end="\n\n")
    print(format_table(*summary_rows(clips)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
