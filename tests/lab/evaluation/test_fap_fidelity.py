"""The FAP-fidelity tool: what counts as moving, r and RMSE, and the two CSVs it reads."""

import csv

import numpy as np
import pytest

from lab.evaluation.fap_fidelity import (
    FidelityError,
    clip_fidelity,
    compare_files,
    main,
    score_fap,
    summary_rows,
)
from analyzer.outputs import csv_columns
from synthesizer.sinks import CSV_COLUMNS as REPLAY_COLUMNS

rng = np.random.default_rng(7)
T = np.linspace(0, 4 * np.pi, 200)


def test_a_rebuilt_fap_that_follows_scores_one_and_its_amplitude_error_shows_in_rmse():
    measured = 100 * np.sin(T) + rng.normal(0, 1, T.size)
    s = score_fap(59, measured, 0.5 * measured + 10)
    assert s.moves and s.r == pytest.approx(1.0)
    assert s.rmse_fapu == pytest.approx(np.sqrt(np.mean((0.5 * measured - 10) ** 2)))


def test_a_constant_avatar_on_a_moving_face_counts_as_zero_not_as_missing():
    s = score_fap(3, 200 * np.sin(T), np.zeros_like(T))
    assert s.moves and s.r == 0.0


def test_noise_or_a_single_glitch_is_not_motion():
    still = rng.normal(0, 3, T.size)
    assert not score_fap(31, still, still).moves  # span ~ 10 FAPU < 30
    glitch = still.copy()
    glitch[5] = 500.0  # one tracking glitch
    assert not score_fap(31, glitch, glitch).moves
    loud = rng.normal(0, 20, T.size)  # span ~ 65 FAPU, but it is jitter
    assert not score_fap(31, loud, loud).moves


def test_unmeasured_frames_are_left_out_of_r_and_rmse():
    measured = 100 * np.sin(T)
    rebuilt = measured.copy()
    measured_gaps = measured.copy()
    measured_gaps[::3] = np.nan
    rebuilt[::3] = 1e6  # what the avatar showed while the analyzer measured nothing does not count
    s = score_fap(53, measured_gaps, rebuilt)
    assert s.frames == T.size - len(T[::3]) and s.r == pytest.approx(1.0) and s.rmse_fapu == pytest.approx(0.0)


def test_summary_medians_use_moving_faps_and_name_the_groups():
    follows = 100 * np.sin(T)
    measured = {59: follows, 60: follows, 3: follows, 19: rng.normal(0, 1, T.size)}
    rebuilt = {59: follows, 60: -follows, 3: np.zeros_like(T), 19: follows}
    clip = clip_fidelity("c", measured, rebuilt)
    header, rows = summary_rows([clip])
    row = dict(zip(header, rows[0]))
    assert row["moving FAPs"] == 3  # 19 does not move
    assert row["median r (moving)"] == pytest.approx(0.0)  # r = 1, -1, 0
    assert row["median r, brows + lip corners"] == pytest.approx(0.0)  # 59 and 60: r = 1 and -1
    assert row["median r, jaw"] == 0.0 and np.isnan(row["median r, eyelids"])
    assert rows[-1][0] == "all clips"
    with pytest.raises(FidelityError):
        clip_fidelity("bad", {3: follows}, {3: follows[:-1]})


def _write(path, columns, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow({c: r.get(c, "") for c in columns})


def test_reads_the_analyzer_csv_and_the_replay_csv_as_written_today(tmp_path, capsys):
    """Column names come from the analyzer's and the synthesizer's own writers, so a renamed
    column breaks this test rather than silently dropping a FAP from the table."""
    n = 60
    smile = 300 * np.sin(np.linspace(0, np.pi, n))
    measured = [{"frame": t, "fap_59": f"{smile[t]:.2f}", "fap_59_": f"{-smile[t]:.2f}",
                 "fap_3": "" if t % 2 else "5"} for t in range(n)]
    rebuilt = [{"frame": t, "fap_59": f"{0.8 * smile[t]:.3f}", "fap_3": "0.000"} for t in range(n)]
    _write(tmp_path / "m.csv", csv_columns(), measured)
    _write(tmp_path / "r.csv", REPLAY_COLUMNS, rebuilt)
    clip = compare_files("x", tmp_path / "m.csv", tmp_path / "r.csv")
    by_fap = {s.fap: s for s in clip.scores}
    assert by_fap[59].moves and by_fap[59].r == pytest.approx(1.0, abs=1e-4)
    assert by_fap[3].frames == n // 2 and not by_fap[3].moves
    assert main([str(tmp_path / "m.csv"), str(tmp_path / "r.csv"), "--per-fap"]) == 0
    assert "all clips" in capsys.readouterr().out
    _write(tmp_path / "short.csv", REPLAY_COLUMNS, rebuilt[:-1])
    assert main([str(tmp_path / "m.csv"), str(tmp_path / "short.csv")]) == 2
    assert "not the same run" in capsys.readouterr().err
