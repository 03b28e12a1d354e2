"""lab.compare_csv: identical analyses compare the same; a moved FAP or a lost face does not."""

import csv

from analyzer.outputs import csv_columns
from lab.compare_csv import main


def _write(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=csv_columns())
        w.writeheader()
        for r in rows:
            w.writerow(r)
    return path


def _row(frame, success=1, fap3="0.50"):
    row = {c: "" for c in csv_columns()}
    row.update(frame=frame, timestamp_s=f"{frame / 30:.4f}", success=success, confidence="0.9",
               yaw_deg="1.000", pitch_deg="-2.000", roll_deg="0.500", fap_3=fap3)
    return row


def test_same_and_different(tmp_path, capsys):
    a = _write(tmp_path / "a.csv", [_row(0), _row(1)])
    assert main([str(a), str(_write(tmp_path / "b.csv", [_row(0), _row(1)]))]) == 0
    moved = _write(tmp_path / "c.csv", [_row(0), _row(1, fap3="0.75")])
    assert main([str(a), str(moved)]) == 1
    assert "fap_fapu     max |diff| 0.25" in capsys.readouterr().out
    assert main([str(a), str(moved), "--tolerance-fapu", "0.3"]) == 0
    lost = _write(tmp_path / "d.csv", [_row(0), _row(1, success=0)])
    assert main([str(a), str(lost)]) == 1
