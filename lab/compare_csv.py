"""Do two analyzer CSVs of the same frames measure the same?  ``python -m lab.compare_csv A.csv B.csv``

For a change meant to leave the measurements alone (a faster landmarker configuration, a new
thread layout), run the analyzer before and after on the same clip with ``--csv`` and compare:
per frame, which frames found a face; for frames with a face in both, the largest and the
median absolute difference of the head pose (degrees) and of every FAP (FAPU), and of the
expression probabilities.  ``--tolerance-deg`` / ``--tolerance-fapu`` (default 0: identical)
set what counts as the same; the exit status is 1 when any difference exceeds them.

Compare the same configuration run twice to see the run-to-run noise first; MediaPipe on the
CPU (XNNPACK) is deterministic here, so that noise is zero and "the same" means identical.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from analyzer.outputs import FAP_COLUMNS, PROBABILITY_COLUMNS

POSE_COLUMNS = ("yaw_deg", "pitch_deg", "roll_deg")


def read_rows(path: Path) -> dict[str, dict[str, str]]:
    """Rows keyed by frame (or source, for stills)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    key = "source" if rows and "source" in rows[0] else "frame"
    return {r[key]: r for r in rows}


def _values(rows: list[dict[str, str]], columns: tuple[str, ...]) -> np.ndarray:
    """(n, len(columns)) float, NaN where a cell is empty (not measured)."""
    return np.array([[float(r[c]) if r.get(c, "") != "" else np.nan for c in columns] for r in rows], dtype=float)


def compare(a: dict[str, dict[str, str]], b: dict[str, dict[str, str]]) -> dict:
    """The differences between two CSVs' common frames (see the module docstring)."""
    common = [k for k in a if k in b]
    both = [k for k in common if a[k]["success"] == "1" == b[k]["success"]]
    out = {"frames_a": len(a), "frames_b": len(b), "common": len(common), "with_face_in_both": len(both),
           "face_disagreements": sum(a[k]["success"] != b[k]["success"] for k in common)}
    for name, columns in (("pose_deg", POSE_COLUMNS), ("fap_fapu", FAP_COLUMNS),
                          ("probability", PROBABILITY_COLUMNS)):
        va, vb = _values([a[k] for k in both], columns), _values([b[k] for k in both], columns)
        missing = np.isnan(va) != np.isnan(vb)
        diff = np.abs(va - vb)[~np.isnan(va) & ~np.isnan(vb)]
        out[name] = {"max": float(diff.max()) if diff.size else 0.0,
                     "median": float(np.median(diff)) if diff.size else 0.0,
                     "missing_in_one": int(missing.sum())}
    return out


def report(result: dict, tolerance_deg: float, tolerance_fapu: float) -> tuple[str, bool]:
    """(text, same): same when faces agree and pose/FAP differences are within the tolerances."""
    lines = [f"frames: {result['frames_a']} vs {result['frames_b']}, {result['common']} in common, "
             f"{result['with_face_in_both']} with a face in both, {result['face_disagreements']} disagree on the face"]
    for name in ("pose_deg", "fap_fapu", "probability"):
        r = result[name]
        lines.append(f"{name:12s} max |diff| {r['max']:.6g}  median {r['median']:.6g}  "
                     f"measured in one only: {r['missing_in_one']}")
    same = (result["face_disagreements"] == 0 and result["frames_a"] == result["frames_b"] == result["common"]
            and result["pose_deg"]["max"] <= tolerance_deg and result["fap_fapu"]["max"] <= tolerance_fapu
            and result["pose_deg"]["missing_in_one"] == result["fap_fapu"]["missing_in_one"] == 0)
    lines.append("same measurements" if same else "DIFFERENT measurements")
    return "\n".join(lines), same


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lab.compare_csv", description=__doc__.splitlines()[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--tolerance-deg", type=float, default=0.0, help="largest pose difference that counts as same")
    p.add_argument("--tolerance-fapu", type=float, default=0.0, help="largest FAP difference that counts as same")
    args = p.parse_args(argv)
    for path in (args.a, args.b):
        if not path.is_file():
            print(f"compare_csv: error: {path}: no such file", file=sys.stderr)
            return 2
    text, same = report(compare(read_rows(args.a), read_rows(args.b)), args.tolerance_deg, args.tolerance_fapu)
    print(text)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
