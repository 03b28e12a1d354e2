"""Replaying recordings (library and CLI): frame for frame like a live session, cut tails reported."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from protocol.asset_dir import PROJECT_ROOT
from protocol.header import SessionHeader
from protocol.recording import RecordingWriter
from synthesizer.pipeline import FrameRenderer
from synthesizer.replay import ReplayError, render_recording

from synth_helpers import frames, video_frame_count



@pytest.fixture
def recording(tmp_path, fingerprint):
    path = tmp_path / "take.nb"
    with RecordingWriter(path, SessionHeader(25.0, fingerprint, session_name="take")) as w:
        for f in frames(8):
            w.write_frame(f)
    return path


def test_replay_renders_every_frame_and_matches_the_live_path(recording, tmp_path):
    out = tmp_path / "take.mp4"
    pngs = tmp_path / "pngs"
    stats = render_recording(recording, out, width=160, height=120, frames_dir=pngs, csv_path=tmp_path / "f.csv")
    assert stats["frames"] == 8 and stats["truncated_bytes"] == 0 and stats["error"] is None
    assert stats["header_fps"] == 25.0 and stats["fps"] > 0
    assert video_frame_count(out) == 8
    cap = cv2.VideoCapture(str(out))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(25.0)
    cap.release()
    assert len(list(pngs.glob("frame_*.png"))) == 8
    with open(tmp_path / "f.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 8
    # The PNG of frame 7 is exactly what the renderer draws for that frame.
    from protocol.recording import read_recording
    frame = read_recording(recording).frames[7]
    r = FrameRenderer(160, 120, channel_order="bgr")
    try:
        expected = r.render(frame.probabilities, frame.yaw, frame.pitch, frame.roll)
    finally:
        r.close()
    assert np.array_equal(cv2.imread(str(pngs / "frame_000007.png")), expected)


def test_a_cut_recording_renders_its_whole_frames_and_reports_the_tail(recording, tmp_path):
    data = recording.read_bytes()
    recording.write_bytes(data[:-4])  # the last frame is cut in half
    stats = render_recording(recording, tmp_path / "cut.mp4", width=160, height=120)
    assert stats["frames"] == 7 and stats["truncated_bytes"] == 5
    assert video_frame_count(tmp_path / "cut.mp4") == 7


def test_bad_bytes_mid_file_stop_the_replay_with_a_playable_video(recording, tmp_path):
    data = bytearray(recording.read_bytes())
    header_size = len(data) - 8 * 9
    data[header_size + 3 * 9] = 200  # frame 3's probabilities no longer sum to 255
    recording.write_bytes(bytes(data))
    stats = render_recording(recording, tmp_path / "bad.mp4", width=160, height=120)
    assert stats["frames"] == 3 and "255" in stats["error"]
    assert video_frame_count(tmp_path / "bad.mp4") == 3


def test_not_a_recording_is_a_clear_error(tmp_path):
    junk = tmp_path / "junk.nb"
    junk.write_bytes(b"this is not a recording")
    with pytest.raises(ReplayError, match="not a ninebyte recording"):
        render_recording(junk, tmp_path / "x.mp4")
    with pytest.raises(ReplayError, match="no such recording"):
        render_recording(tmp_path / "missing.nb", tmp_path / "x.mp4")


def _cli(*args, cwd=PROJECT_ROOT):
    return subprocess.run([sys.executable, "-m", "synthesizer", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_cli_replay_prints_a_summary_and_writes_stats(recording, tmp_path):
    stats_path = tmp_path / "stats.json"
    done = _cli("replay", str(recording), "--out", str(tmp_path / "cli.mp4"), "--size", "160x120",
                "--stats-json", str(stats_path))
    assert done.returncode == 0, done.stderr
    assert "8 frames" in done.stdout
    stats = json.loads(stats_path.read_text())
    assert stats["frames"] == 8 and stats["fps"] > 0
    assert set(stats["stage_ms"]) == {"decode", "bn", "deform", "render", "write"}
    assert video_frame_count(tmp_path / "cli.mp4") == 8


def test_cli_bad_input_is_one_line_without_a_traceback(tmp_path):
    done = _cli("replay", str(tmp_path / "missing.nb"), "--out", str(tmp_path / "x.mp4"))
    assert done.returncode == 1
    assert "Traceback" not in done.stderr
    assert "replay failed" in done.stderr and "no such recording" in done.stderr
    done = _cli("replay", "x.nb", "--out", "y.mp4", "--size", "big")
    assert done.returncode == 2 and "640x480" in done.stderr and "Traceback" not in done.stderr


_LOG_LINE = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ [A-Z]+ ")


def _said(stderr: str) -> list[str]:
    """stderr less its log lines: what the command itself told the user."""
    return [line for line in stderr.splitlines() if line.strip() and not _LOG_LINE.match(line)]


def test_cli_bad_bytes_mid_recording_are_one_line_and_the_video_keeps_the_frames_before(recording, tmp_path):
    data = bytearray(recording.read_bytes())
    data[len(data) - 8 * 9 + 3 * 9] = 200  # frame 3's probabilities no longer sum to 255
    recording.write_bytes(bytes(data))
    done = _cli("replay", str(recording), "--out", str(tmp_path / "bad.mp4"), "--size", "160x120")
    assert done.returncode == 1 and "Traceback" not in done.stderr
    said = _said(done.stderr)
    assert len(said) == 1 and "stopped at bad bytes" in said[0] and str(recording) in said[0], done.stderr
    assert video_frame_count(tmp_path / "bad.mp4") == 3


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full to stand for a full disk")
def test_cli_a_full_disk_is_one_line_naming_the_output_not_bad_bytes(recording, tmp_path):
    done = _cli("replay", str(recording), "--out", "/dev/full", "--size", "160x120")
    assert done.returncode == 1 and "Traceback" not in done.stderr
    said = _said(done.stderr)
    assert len(said) == 1 and "cannot write /dev/full: No space left on device" in said[0], done.stderr
    assert "bad bytes" not in done.stderr + done.stdout and "SinkError" not in said[0]


def test_inspect_writes_the_pictures(tmp_path):
    done = _cli("inspect", "--out", str(tmp_path / "pics"))
    assert done.returncode == 0, done.stderr
    strip = cv2.imread(str(tmp_path / "pics" / "expressions_apex.png"))
    assert strip.shape == (240, 7 * 320, 3)
    tiles = [strip[:, i * 320:(i + 1) * 320].astype(int) for i in range(7)]
    # each expression's apex differs from neutral
    assert all(np.abs(t - tiles[0]).mean() > 1.0 for t in tiles[1:])
    mesh = cv2.imread(str(tmp_path / "pics" / "mesh_feature_points.png"))
    assert mesh is not None and mesh.shape[0] > 500
    assert ((mesh[..., 2] > 200) & (mesh[..., 1] < 60)).sum() > 50  # red feature-point marks
    assert cv2.imread(str(tmp_path / "pics" / "pose.png")) is not None


def test_inspect_without_pyvista_says_which_extra(tmp_path):
    """The runtime install (Docker image) leaves pyvista out: one line naming the extra, no traceback."""
    (tmp_path / "pyvista.py").write_text("raise ImportError('pyvista is not installed here')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")])))
    done = subprocess.run([sys.executable, "-m", "synthesizer", "inspect", "--out", str(tmp_path / "pics")],
                          cwd=PROJECT_ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.strip() == "synthesizer inspect: needs pyvista: pip install 'ninebyte[inspect]'"
    assert not (tmp_path / "pics").exists()


def test_cli_unwritable_output_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    done = _cli("inspect", "--out", str(blocker / "sub"))
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
