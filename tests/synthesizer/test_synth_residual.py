"""The synthesis end of the residual layer: the eyes turn, the lids meet, the jaw carries the lower
lip once, and a layered frame (live or replayed) is drawn with the layer's FAPs."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from protocol.frame import Frame
from protocol.header import SessionHeader
from protocol.recording import RecordingWriter
from protocol.residual import Residual, layout_channels
from synthesizer.interpretation import CLOSED_GAP, MOUTH, FapInterpreter, measure_faps
from synthesizer.pipeline import FaceAnimator, FrameRenderer, default_interpreter, default_rig
from synthesizer.replay import render_recording

AU = 1e-5


@pytest.fixture(scope="module")
def rig():
    return default_rig()


def gaze_of(vertices, eye) -> np.ndarray:
    d = vertices[eye.front_vertex] - eye.centre
    return d / np.linalg.norm(d)


@pytest.mark.parametrize("fap, eye_index, expected", [(23, 0, (1, 0)), (24, 1, (1, 0)), (25, 0, (0, -1)), (26, 1, (0, -1))])
def test_an_eyeball_fap_turns_its_eyeball_by_its_angle(rig, fap, eye_index, expected):
    face = rig.model
    eye, other = face.eyes[eye_index], face.eyes[1 - eye_index]
    v = rig.deform({fap: math.radians(20) / AU})
    g = gaze_of(v, eye)
    assert math.degrees(math.acos(g[2])) == pytest.approx(20.0, abs=0.5)  # off the straight-ahead axis by 20°
    assert np.sign(g[:2]).tolist() == list(expected)  # yaw + toward the face's left, pitch + down
    assert np.allclose(v[other.vertices], face.vertices[other.vertices])  # the other eye keeps its own
    radii = np.linalg.norm(v[eye.vertices] - eye.centre, axis=1)
    assert np.allclose(radii, eye.radius, rtol=0.02)  # it turns, it does not deform
    skin = face.face_vertices
    assert np.allclose(v[skin], face.vertices[skin])  # the lids stay where they are


def test_a_measured_jaw_drop_opens_the_mouth_once_and_reads_back_as_measured(rig):
    interpret = default_interpreter()
    face = rig.model
    # A face that dropped its jaw, as the analyzer measures it: the lips part by 800 MNS (FAP 3), the
    # lower lip 800 below its neutral height (FAP 5), the chin boss and the lip corners with it.
    measured = {3: 800.0, 4: 0.0, 5: -800.0, 16: -150.0, 17: 0.0, 18: -700.0, 53: -40.0, 54: -40.0, 59: -500.0, 60: -500.0}
    v = rig.deform(interpret(measured))
    assert measure_faps(face, v, MOUTH) == pytest.approx([measured[n] for n in MOUTH], abs=12.0)
    assert interpret(measured)[3] > 0  # it is the jaw that opens
    naive = measure_faps(face, rig.deform(measured), MOUTH)
    assert naive[MOUTH.index(3)] > 1.8 * measured[3]  # read literally, the lower lip dropped twice
    jaw = face.cavity_jaw
    assert (v[jaw, 1] < face.vertices[jaw, 1] - 0.5).all()  # the lower teeth go down with the jaw


def test_upper_lids_meet_the_lower_ones_and_never_pass_them(rig):
    interpret = default_interpreter()
    face = rig.model
    top, bottom = face.feature_vertices["3.1"], face.feature_vertices["3.3"]
    for upper, lower in ((1300.0, -100.0), (1024.0 - CLOSED_GAP / 2, 0.0), (1100.0, 60.0)):
        a = interpret({19: upper, 21: lower})
        v = rig.deform(a)
        assert v[top, 1] == pytest.approx(v[bottom, 1], abs=0.01), (upper, lower)  # shut: the margins meet
    half = interpret({19: 500.0, 21: 0.0})
    assert half[19] == 500.0  # a half-closed eye stays half closed


def test_a_layered_frame_is_drawn_with_the_layer_and_a_nine_byte_one_as_before():
    animator = FaceAnimator()
    p = (0.05, 0.05, 0.05, 0.05, 0.05, 0.75)  # surprise: the expression model opens the jaw
    values = [120.0, 1024.0, 0.0, math.radians(25) / AU, 0.0, 0.0, 0.0]
    layered = Frame(p, 0, 0, 0, Residual.from_values(1, values))
    plain = Frame(p, 0, 0, 0)
    faps = animator.frame_fap_values(layered)
    assert faps[3] == 120.0  # the person's jaw, not the model's
    assert faps[19] + faps[21] == pytest.approx(1024.0) and faps[20] + faps[22] == pytest.approx(0.0)  # eyes as closed
    assert faps[23] == faps[24] == pytest.approx(math.radians(25) / AU, abs=320)
    assert animator.frame_fap_values(plain) == animator.fap_values(p)
    renderer = FrameRenderer(96, 72)
    try:
        a, b = renderer.render_frame(layered), renderer.render_frame(plain)
    finally:
        renderer.close()
    assert a.fap_values == faps and not np.array_equal(a.image, b.image)


def test_a_layered_recording_replays_with_the_layer_s_faps(tmp_path, fingerprint):
    k = len(layout_channels(1))
    path = tmp_path / "layered.nb"
    jaws = [0.0, 200.0, 400.0, 600.0, None]
    with RecordingWriter(path, SessionHeader.with_residual(1, k, fps=25.0, model_fingerprint=fingerprint)) as w:
        for jaw in jaws:
            w.write_frame(Frame((1, 1, 1, 1, 1, 1), 0, 0, 0, Residual.from_values(1, [jaw, 0.0, 0.0, 0.0, 0.0, None, None])))
    stats = render_recording(path, tmp_path / "l.mp4", width=96, height=72, csv_path=tmp_path / "l.csv")
    assert stats["frames"] == len(jaws) and stats["error"] is None
    with open(tmp_path / "l.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    neutral_jaw = FaceAnimator().fap_values((1 / 6,) * 6)[3]
    assert [float(r["fap_3"]) for r in rows] == pytest.approx([0.0, 200.0, 400.0, 600.0, neutral_jaw], abs=1e-3)
    assert {"fap_23", "fap_26"} <= set(rows[0])


def test_a_layered_session_live_and_its_recording_replayed_give_the_same_frames(server, fingerprint, tmp_path):
    import socket

    from protocol.reply import Accept
    from synth_helpers import read_reply, wait_for

    port, stop, out = server
    header = SessionHeader.with_residual(1, len(layout_channels(1)), fps=25.0, model_fingerprint=fingerprint,
                                         session_name="layered")
    sent = [Frame((0.1 + 0.15 * (i % 5), 0.1, 0.1, 0.1, 0.1, 0.2), 2 * i, -i, 0,
                  Residual.from_values(1, [90.0 * i, 128.0 * i, None if i == 3 else 64.0 * i, 3000.0 * i - 9000,
                                           -1500.0 * i, 0.5 * i - 1, None])) for i in range(8)]
    wire = header.encode() + b"".join(f.encode() for f in sent)
    with socket.create_connection(("127.0.0.1", port), timeout=20) as sock:
        sock.sendall(header.encode())
        assert read_reply(sock) == Accept()
        sock.sendall(wire[len(header.encode()):])
    assert wait_for(lambda: len(stop.server.results) >= 1)
    live = stop.server.results[0]
    assert live.ok and live.frames == len(sent), live.reason
    recording = tmp_path / "layered.nb"
    recording.write_bytes(wire)  # a recording is the wire bytes
    render_recording(recording, tmp_path / "replay.mp4", width=160, height=120, csv_path=tmp_path / "replay.csv")
    with open(live.csv, newline="") as f_live, open(tmp_path / "replay.csv", newline="") as f_replay:
        live_rows, replay_rows = list(csv.DictReader(f_live)), list(csv.DictReader(f_replay))
    assert live_rows == replay_rows and len(live_rows) == len(sent)
    assert [float(r["fap_3"]) for r in live_rows] == pytest.approx([90.0 * i for i in range(8)], abs=1e-3)
