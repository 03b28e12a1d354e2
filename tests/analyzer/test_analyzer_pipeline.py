"""End to end on real clips: CSV and recording agree; no face -> neutral drift, no crash."""

import csv
import json

import numpy as np
import pytest

from analyzer.daemon import Analyzer, AnalyzerConfig
from analyzer.outputs import EXTRA_COLUMNS, FAP_COLUMNS, PROBABILITY_COLUMNS, csv_columns
from analyzer.pipeline import analyze_frames, load_expression_filter
from protocol.frame import ANGLE_STEP_DEG
from protocol.recording import read_recording
from analyzer_helpers import asset


def test_csv_and_recording_agree(tmp_path, model_and_fingerprint):
    rec, table, stats_path = tmp_path / "s.nb", tmp_path / "s.csv", tmp_path / "s.json"
    cfg = AnalyzerConfig(source=str(asset("single_face.mp4")), record=str(rec), csv=str(table),
                         stats_json=str(stats_path), max_frames=40, quiet=True, session_name="golden")
    stats = Analyzer(cfg).run()
    rows = list(csv.DictReader(open(table)))
    assert tuple(rows[0].keys()) == csv_columns()
    recording = read_recording(rec)
    assert recording.truncated_bytes == 0
    assert len(rows) == len(recording.frames) == stats["frames"] == 40
    assert recording.header.session_name == "golden"
    assert recording.header.model_fingerprint == model_and_fingerprint[1]
    assert recording.header.fps == pytest.approx(30.0, abs=0.01)
    assert json.loads(stats_path.read_text()) == stats
    assert set(stats) >= {"frames", "frames_with_face", "fps", "stage_ms"}
    assert set(stats["stage_ms"]) == {"decode", "track", "pose", "faps", "dbn", "send"}
    assert stats["frames_with_face"] == sum(r["success"] == "1" for r in rows) > 30
    for row, frame in zip(rows, recording.frames):
        p = np.array([float(row[c]) for c in PROBABILITY_COLUMNS])
        assert p.sum() == pytest.approx(1.0, abs=1e-5)
        q = np.array([frame.as_dict()[c[2:]] for c in PROBABILITY_COLUMNS])
        assert np.abs(q - p).max() <= 1 / 306 + 1e-9  # the codec's proven bound
        if row["success"] == "1":
            for axis, value in zip(("yaw_deg", "pitch_deg", "roll_deg"), (frame.yaw, frame.pitch, frame.roll)):
                # the CSV keeps 3 decimals: half a step plus half of its last digit
                assert value == pytest.approx(float(row[axis]), abs=ANGLE_STEP_DEG / 2 + 5e-4 + 1e-9)
            assert all(row[c] != "" for c in FAP_COLUMNS + EXTRA_COLUMNS)  # a frontal webcam face: all measured
    # The clip goes from neutral to a smile: the lip corners stretch, on the outer and the inner contour.
    for pair in (("fap_53", "fap_54"), ("fap_6", "fap_7")):
        first = np.mean([float(r[pair[0]]) + float(r[pair[1]]) for r in rows[:5]])
        last = np.mean([float(r[pair[0]]) + float(r[pair[1]]) for r in rows[-5:]])
        assert last > first


def test_no_face_drifts_to_neutral_without_crashing():
    filt, _ = load_expression_filter()
    filt_results = list(analyze_frames(str(asset("no_face.mp4")), expression_filter=filt, max_frames=30))
    assert len(filt_results) == 30
    assert not any(r.success for r in filt_results)
    assert all(r.faps is None and r.pose_angles is None for r in filt_results)
    final = filt_results[-1].probabilities
    assert np.abs(final - 1 / 6).max() < 0.02
    assert all(len(r.frame_bytes) == 9 for r in filt_results)


def test_face_then_no_face_relaxes_toward_uniform():
    filt, _ = load_expression_filter()
    results = list(analyze_frames(str(asset("face_noface.mov")), expression_filter=filt))
    success = [r.success for r in results]
    assert any(success) and not all(success)
    last_face = max(i for i, s in enumerate(success) if s)
    if last_face >= len(results) - 5:
        pytest.skip("clip ends with a face")
    def distance(p):
        return float(np.abs(p - 1 / 6).sum())
    at_loss = distance(results[last_face].probabilities)
    at_end = distance(results[-1].probabilities)
    assert at_end <= at_loss + 1e-9
    assert results[-1].pose_angles is None and results[-1].faps is None


def test_analyze_frames_without_model_gives_faps_only():
    results = list(analyze_frames(str(asset("single_face.mp4")), max_frames=8, neutral="generic"))
    assert len(results) == 8 and all(r.success for r in results)
    assert all(r.probabilities is None and r.frame_bytes is None for r in results)
    assert all(isinstance(r.faps, dict) and r.faps["3"] is not None for r in results)


def test_an_output_failing_mid_run_stops_the_decode_thread_before_the_source_closes(tmp_path, monkeypatch):
    import threading

    from analyzer import outputs, sources

    written = []
    real_write = outputs.CsvSink.write

    def write_then_fail(self, r):
        if len(written) == 2:
            raise OSError("disk full")
        written.append(r.index)
        real_write(self, r)

    decoding_at_close = []
    real_close = sources.VideoFileSource.close
    before = set(threading.enumerate())  # only this run's decode thread counts

    def close(self):
        decoding_at_close.append(any(t.name in ("decode", "track") and t.is_alive()
                                     for t in set(threading.enumerate()) - before))
        real_close(self)

    monkeypatch.setattr(outputs.CsvSink, "write", write_then_fail)
    monkeypatch.setattr(sources.VideoFileSource, "close", close)
    cfg = AnalyzerConfig(source=str(asset("single_face.mp4")), csv=str(tmp_path / "s.csv"), quiet=True, use_model=False)
    with pytest.raises(OSError, match="disk full"):
        Analyzer(cfg).run()
    assert written == [0, 1]
    assert decoding_at_close == [False]  # the source was released after its reader threads ended


def test_the_daemon_runs_opencv_without_its_thread_pool(tmp_path):
    """A fresh process (OpenCV's pool is process-wide): the pool is on until the daemon runs."""
    import subprocess
    import sys

    code = ("import cv2; from analyzer.daemon import Analyzer, AnalyzerConfig; before = cv2.getNumThreads(); "
            f"Analyzer(AnalyzerConfig(source={str(asset('single_face.mp4'))!r}, csv={str(tmp_path / 's.csv')!r}, "
            "max_frames=2, quiet=True, use_model=False)).run(); print(before, cv2.getNumThreads())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    before, after = map(int, out.stdout.split())
    assert after == 1 and (before > 1 or __import__("os").cpu_count() == 1)
