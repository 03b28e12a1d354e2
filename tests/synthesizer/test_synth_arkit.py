"""ARKit blendshapes from the rebuilt FAPs: Live Link Face's columns, the mapping, replay and live."""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from protocol.frame import encode_frame
from protocol.header import SessionHeader
from protocol.recording import RecordingWriter
from synth_helpers import frames, open_session, wait_for
from synthesizer.arkit import COLUMNS, SHAPES, UNCOVERED, ArkitMapping, timecode

# Live Link Face's CSV header, as the app writes it (Timecode, BlendShapeCount, 52 shapes, 9 rotations).
LIVE_LINK_FACE = (
    "Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,EyeLookUpLeft,"
    "EyeSquintLeft,EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,EyeLookOutRight,EyeLookUpRight,"
    "EyeSquintRight,EyeWideRight,JawForward,JawRight,JawLeft,JawOpen,MouthClose,MouthFunnel,MouthPucker,"
    "MouthRight,MouthLeft,MouthSmileLeft,MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,"
    "MouthDimpleRight,MouthStretchLeft,MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,"
    "MouthShrugUpper,MouthPressLeft,MouthPressRight,MouthLowerDownLeft,MouthLowerDownRight,MouthUpperUpLeft,"
    "MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,BrowOuterUpLeft,BrowOuterUpRight,CheekPuff,"
    "CheekSquintLeft,CheekSquintRight,NoseSneerLeft,NoseSneerRight,TongueOut,HeadYaw,HeadPitch,HeadRoll,"
    "LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll").split(",")


@pytest.fixture(scope="module")
def animator():
    from synthesizer.pipeline import FaceAnimator
    return FaceAnimator()


def weights(animator, p) -> dict[str, float]:
    return dict(zip(SHAPES, ArkitMapping(animator.synthesizer)(animator.fap_values(p))))


def test_columns_are_live_link_faces():
    assert list(COLUMNS) == LIVE_LINK_FACE and len(SHAPES) == 52


def test_expressions_drive_their_shapes(animator):
    neutral = weights(animator, np.full(6, 1 / 6))
    assert max(neutral.values()) < 0.05
    smile = weights(animator, [0.95, 0.01, 0.01, 0.01, 0.01, 0.01])
    assert smile["MouthSmileLeft"] > 0.9 and smile["MouthSmileRight"] > 0.9
    assert smile["MouthFrownLeft"] == smile["MouthFrownRight"] == 0
    surprise = weights(animator, [0.01, 0.01, 0.01, 0.01, 0.01, 0.95])
    assert surprise["JawOpen"] > 0.8 and surprise["BrowInnerUp"] > 0.5 and surprise["BrowOuterUpLeft"] > 0.5
    anger = weights(animator, [0.01, 0.01, 0.95, 0.01, 0.01, 0.01])
    assert anger["BrowDownLeft"] > 0.5 and anger["BrowInnerUp"] < 0.05
    for w in (smile, surprise, anger):
        assert all(0 <= v <= 1 for v in w.values()) and all(w[s] == 0 for s in UNCOVERED)


def test_lids_and_gaze_are_per_eye(animator):
    mapping = ArkitMapping(animator.synthesizer)
    w = dict(zip(SHAPES, mapping({19: 1024.0, 20: 512.0, 23: 0.3e5, 26: -0.2e5})))
    assert w["EyeBlinkLeft"] == 1 and w["EyeBlinkRight"] == pytest.approx(0.5)
    assert w["EyeLookOutLeft"] > 0 and w["EyeLookInLeft"] == 0 and w["EyeLookUpRight"] > 0
    assert w["EyeLookDownRight"] == 0 and w["EyeLookOutRight"] == 0


def test_timecode():
    assert timecode(0, 30) == "00:00:00:00.000"
    assert timecode(31, 30) == "00:00:01:01.000"
    assert timecode(30 * 3661 + 5, 30) == "01:01:01:05.000"
    assert timecode(1, 60) == "00:00:00:01.000"


def read_rows(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == LIVE_LINK_FACE
    return rows[1:]


def test_replay_writes_one_row_per_frame(tmp_path, fingerprint):
    rec = tmp_path / "take.nb"
    sent = frames(12, yaw_step=3.0)
    with RecordingWriter(rec, SessionHeader(30.0, fingerprint, session_name="take")) as w:
        for raw in sent:
            w.write_frame(raw)
    out = tmp_path / "take.arkit.csv"
    run = subprocess.run([sys.executable, "-m", "synthesizer", "replay", str(rec), "--out", str(tmp_path / "t.mp4"),
                          "--size", "96x72", "--arkit-csv", str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    rows = read_rows(out)
    assert len(rows) == len(sent) and {r[1] for r in rows} == {"61"}
    values = np.array([[float(v) for v in r[2:54]] for r in rows])
    assert values.min() >= 0 and values.max() <= 1
    smile = LIVE_LINK_FACE.index("MouthSmileLeft")
    assert float(rows[-1][smile]) > float(rows[0][smile])  # the clip goes from neutral to a smile
    yaw = [float(r[LIVE_LINK_FACE.index("HeadYaw")]) for r in rows]
    assert yaw[0] == pytest.approx(math.radians((0 - 6) * 3.0), abs=0.01)


def test_live_sessions_write_their_arkit_csv(tmp_path, fingerprint):
    from synthesizer.server import run_in_thread
    port, stop = run_in_thread(tmp_path / "out", port=0, width=96, height=72, idle_timeout=5, workers="thread",
                               arkit_csv=True)
    try:
        sock, _ = open_session(port, fingerprint, name="live")
        sock.sendall(b"".join(encode_frame(np.eye(6)[i % 6] + 0.05, 0, 0, 0) for i in range(9)))
        sock.close()
        assert wait_for(lambda: len(stop.server.results) == 1)
    finally:
        stop()
    (path,) = (tmp_path / "out").glob("*.arkit.csv")
    assert len(read_rows(path)) == 9
