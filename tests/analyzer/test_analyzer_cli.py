"""The CLI as users run it: bad sources give one line and a non-zero exit, never a traceback."""

import csv
import os
import re
import shutil
import subprocess
import sys

import pytest

from analyzer_helpers import FrameServer, asset, write_black_png
from lab.shared_data import SHARED_DATA
from protocol.asset_dir import PROJECT_ROOT


def run_cli(*args, env=None, timeout=120):
    full_env = dict(os.environ, PYTHONPATH=str(PROJECT_ROOT), **(env or {}))
    return subprocess.run([sys.executable, "-m", "analyzer", *args], capture_output=True, text=True,
                          cwd=PROJECT_ROOT, env=full_env, timeout=timeout)


_LOG_LINE = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ [A-Z]+ ")


def assert_one_line_error(proc, *needles):
    """A non-zero exit and, beside our own log lines, exactly one line on stderr: the error
    (no traceback, nothing a native library printed)."""
    assert proc.returncode not in (0, None)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip() and not _LOG_LINE.match(line)]
    assert len(lines) == 1 and lines[0].startswith("analyzer: error:"), proc.stderr
    for n in needles:
        assert n in lines[0]


def test_missing_file(tmp_path):
    assert_one_line_error(run_cli(str(tmp_path / "nothing.mp4")), "nothing.mp4", "no such file")


def test_text_file_named_mp4(tmp_path):
    fake = tmp_path / "fake.mp4"
    fake.write_text("this is not a video\n" * 100)
    assert_one_line_error(run_cli(str(fake)), "fake.mp4", "no video stream")


def test_empty_and_cut_videos(tmp_path):
    empty, cut = tmp_path / "empty.mp4", tmp_path / "cut.mp4"
    empty.write_bytes(b"")
    cut.write_bytes(asset("single_face.mp4").read_bytes()[:20000])  # no index: FFmpeg complains of it
    assert_one_line_error(run_cli(str(empty)), "empty.mp4")
    assert_one_line_error(run_cli(str(cut)), "cut.mp4")


def test_damaged_png(tmp_path):
    import cv2

    png = tmp_path / "damaged.png"
    ok, buf = cv2.imencode(".png", cv2.imread(str(asset("single_face.jpg"))))
    data = bytearray(buf.tobytes())
    data[len(data) // 2:len(data) // 2 + 4000] = bytes(range(250)) * 16  # libpng itself would complain on stderr
    png.write_bytes(bytes(data))
    assert_one_line_error(run_cli(str(png)), "damaged.png", "decoded")


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (a device every write to fails: ENOSPC)")
@pytest.mark.parametrize("flag", ["--csv", "--record"])
def test_a_full_disk_is_one_line_naming_the_output(flag):
    proc = run_cli(str(asset("single_face.mp4")), flag, "/dev/full", "--max-frames", "3", "--quiet")
    assert proc.returncode == 1
    assert_one_line_error(proc, "cannot write /dev/full", "No space left on device")


def test_an_existing_recording_under_no_overwrite_is_refused_and_kept(tmp_path):
    kept = tmp_path / "kept.nb"
    kept.write_bytes(b"someone's recording")
    proc = run_cli(str(asset("single_face.mp4")), "--record", str(kept), "--no-overwrite", "--max-frames", "2")
    assert proc.returncode == 2
    assert_one_line_error(proc, "kept.nb: already exists (drop --no-overwrite)")
    assert kept.read_bytes() == b"someone's recording"


def test_an_output_folder_that_is_not_there_is_one_line_naming_the_file(tmp_path):
    proc = run_cli(str(asset("single_face.mp4")), "--csv", str(tmp_path / "nowhere" / "a.csv"), "--max-frames", "2")
    assert proc.returncode == 1
    assert_one_line_error(proc, "cannot write", "a.csv: No such file or directory")
    assert "frames before" not in proc.stderr  # nothing was written: no frames to keep


def test_missing_camera():
    assert_one_line_error(run_cli("/dev/video9"), "/dev/video9")


def test_folder_without_images(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    assert_one_line_error(run_cli(str(tmp_path), "--stills"), "no images")


def test_bad_connect_value():
    proc = run_cli(str(asset("single_face.mp4")), "--connect", "nowhere", "--max-frames", "1")
    assert_one_line_error(proc, "HOST:PORT")


def test_fps_the_header_cannot_carry(tmp_path):
    proc = run_cli(str(asset("single_face.mp4")), "--fps", "-5", "--max-frames", "1")
    assert_one_line_error(proc, "fps", "-5")


@pytest.mark.parametrize("flag, value", [("--fps", "0"), ("--max-frames", "-3"), ("--neutral-frames", "0"),
                                         ("--neutral-frames", "-1")])
def test_values_that_cannot_work_are_refused(flag, value):
    # --no-model: no session header to refuse a bad --fps on its own (it used to run and exit 0)
    proc = run_cli(str(asset("single_face.mp4")), flag, value, "--no-model")
    assert_one_line_error(proc, flag, value)
    assert proc.returncode == 2 and proc.stdout == ""


def test_huge_image_is_refused_from_its_header(tmp_path):
    """A valid 30000x30000 PNG (2.6 MB on disk, 2.7 GB decoded) crashed the landmarker."""
    huge = write_black_png(tmp_path / "huge.png", 30000, 30000)
    proc = run_cli(str(huge), timeout=60)
    assert_one_line_error(proc, "huge.png", "too large")
    assert proc.returncode == 3


def test_a_refused_session_exits_non_zero_after_a_complete_recording(tmp_path):
    from protocol.recording import read_recording

    rec = tmp_path / "r.nb"
    server = FrameServer(b"\x01" * 32)  # another model's fingerprint: every header is MODEL_MISMATCH
    try:
        proc = run_cli(str(asset("single_face.mp4")), "--connect", f"127.0.0.1:{server.port}", "--max-frames", "5",
                       "--record", str(rec), "--quiet")
    finally:
        server.close()
    assert_one_line_error(proc, "MODEL_MISMATCH")
    assert proc.returncode == 5
    assert "frames=5" in proc.stdout and "sent=0" in proc.stdout  # the analysis itself went to the end
    assert len(read_recording(rec).frames) == 5


def test_environment_supplies_the_source(tmp_path):
    proc = run_cli(env={"NINEBYTE_SOURCE": str(tmp_path / "from_env.mp4")})
    assert_one_line_error(proc, "from_env.mp4")


def test_help_lists_environment_variables():
    proc = run_cli("--help")
    assert proc.returncode == 0
    for name in ("NINEBYTE_CONNECT", "NINEBYTE_SOURCE", "NINEBYTE_RECORD"):
        assert name in proc.stdout


def test_stills_folder_one_row_per_image(tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    src = asset("single_face.jpg")
    for name in ("b.jpg", "a.jpg", "c.jpg"):
        shutil.copy(src, photos / name)
    (photos / "blank.png").write_bytes(
        __import__("cv2").imencode(".png", __import__("numpy").zeros((64, 64, 3), "uint8"))[1].tobytes())
    out = tmp_path / "stills.csv"
    proc = run_cli(str(photos), "--stills", "--neutral", "generic", "--csv", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(open(out)))
    assert [r["source"] for r in rows] == ["a.jpg", "b.jpg", "blank.png", "c.jpg"]
    assert [r["success"] for r in rows] == ["1", "1", "0", "1"]
    # Each still is its own session from the prior: identical pictures, identical rows.
    assert rows[0]["p_happiness"] == rows[1]["p_happiness"] == rows[3]["p_happiness"] != ""
    assert rows[0]["fap_3"] == rows[3]["fap_3"] != ""
    assert rows[2]["fap_3"] == "" and rows[2]["yaw_deg"] == ""
    assert "frames=4 with_face=3" in proc.stdout


@pytest.mark.skipif(not (SHARED_DATA / "tcce_dev" / "labels_all.tsv").is_file(),
                    reason="../shared/data/tcce_dev not present")
def test_stills_neutral_from_labels(tmp_path):
    """Each photo measured against its own performer's neutral photos (tcce_dev)."""
    tsv = SHARED_DATA / "tcce_dev" / "labels_all.tsv"
    rows = list(csv.DictReader(open(tsv), delimiter="\t"))
    performer = rows[0]["performer"]
    mine = [r for r in rows if r["performer"] == performer][:6]
    photos = tmp_path / "p"
    photos.mkdir()
    for r in mine:
        shutil.copy(SHARED_DATA / "tcce_dev" / r["path"], photos)
    out = tmp_path / "t.csv"
    proc = run_cli(str(photos), "--stills", "--neutral-from-labels", str(tsv), "--csv", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    got = {r["source"]: r for r in csv.DictReader(open(out))}
    assert set(got) == {os.path.basename(r["path"]) for r in mine}
    neutral = [os.path.basename(r["path"]) for r in mine if r["posed_label"] == "neutral"]
    expressive = [os.path.basename(r["path"]) for r in mine if r["posed_label"] != "neutral"]
    assert neutral and expressive

    def spread(row):
        return sum(abs(float(row[c])) for c in row if c.startswith("fap_") and row[c] != "")

    # Neutral photos sit near their own median; posed expressions move away from it.
    assert max(spread(got[n]) for n in neutral) < max(spread(got[e]) for e in expressive)


def test_sigterm_closes_the_recording_and_prints_the_summary(tmp_path):
    import signal

    from protocol.recording import read_recording
    from analyzer_helpers import wait_for

    rec = tmp_path / "r.nb"
    full_env = dict(os.environ, PYTHONPATH=str(PROJECT_ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "analyzer", str(asset("single_face.mp4")), "--realtime",
                             "--record", str(rec), "--quiet"], cwd=PROJECT_ROOT, env=full_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # Wait for a few frames to land (header 42+ bytes, then 9 per frame).
        assert wait_for(lambda: rec.exists() and rec.stat().st_size > 200, 60)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert "frames=" in out and "interrupted=True" in out
    recording = read_recording(rec)
    assert recording.truncated_bytes == 0 and 0 < len(recording.frames) < 72


def test_bad_neutral_fails_before_any_output_is_written(tmp_path):
    rec = tmp_path / "never.nb"
    proc = run_cli(str(asset("single_face.mp4")), "--neutral", str(asset("no_face.mp4")), "--record", str(rec))
    assert_one_line_error(proc, "no face found in the neutral")
    assert not rec.exists()


def test_missing_token_file_is_one_line(tmp_path):
    proc = run_cli(str(asset("single_face.mp4")), "--connect", "127.0.0.1:9", "--max-frames", "1",
                   env={"NINEBYTE_TOKEN_FILE": str(tmp_path / "absent.token")})
    assert_one_line_error(proc, "token file", "absent.token")
