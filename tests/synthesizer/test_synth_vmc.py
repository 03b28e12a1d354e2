"""The VMC sender against a loopback OSC receiver (python-osc's own server)."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import ThreadingOSCUDPServer

from protocol.frame import decode_frame, encode_frame
from protocol.pose_convention import rotation_matrix
from synth_helpers import open_session, wait_for
from synthesizer.arkit import SHAPES
from synthesizer.vmc import head_rotation_unity, quaternion


@pytest.fixture
def receiver():
    got: list[tuple[str, tuple]] = []
    lock = threading.Lock()

    def record(address, *args):
        with lock:
            got.append((address, args))

    dispatcher = Dispatcher()
    dispatcher.set_default_handler(record)
    server = ThreadingOSCUDPServer(("127.0.0.1", 0), dispatcher)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server.server_address[1], got, lock
    server.shutdown()
    server.server_close()


def test_quaternion_is_the_rotation():
    for yaw, pitch, roll in [(0, 0, 0), (30, -10, 5), (-80, 40, -60), (170, 0, 0)]:
        x, y, z, w = quaternion(rotation_matrix(yaw, pitch, roll))
        r = np.asarray(rotation_matrix(yaw, pitch, roll))
        q = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        assert np.allclose(q, r, atol=1e-9)
    # a turn to the face's own left (yaw > 0) is, for Unity's y-up left-handed avatar, a negative y angle
    assert head_rotation_unity(30, 0, 0)[1] < 0


def test_live_session_frames_reach_a_vmc_receiver(tmp_path, fingerprint, receiver):
    from synthesizer.server import run_in_thread
    osc_port, got, lock = receiver
    port, stop = run_in_thread(tmp_path / "out", port=0, width=96, height=72, idle_timeout=5, workers="thread",
                               vmc=("127.0.0.1", osc_port))
    sent = [encode_frame([0.02, 0.02, 0.02, 0.02, 0.02, 0.9], 20, 0, 0) for _ in range(6)]
    try:
        sock, _ = open_session(port, fingerprint, name="vmc")
        sock.sendall(b"".join(sent))
        assert wait_for(lambda: sum(a == "/VMC/Ext/Blend/Apply" for a, _ in list(got)) == len(sent))
        sock.close()
    finally:
        stop()
    with lock:
        blends = {args[0]: args[1] for address, args in got if address == "/VMC/Ext/Blend/Val"}
        heads = [args for address, args in got if address == "/VMC/Ext/Bone/Pos"]
    assert set(blends) == set(SHAPES)
    assert blends["JawOpen"] > 0.5 and blends["MouthSmileLeft"] == 0  # surprise: the jaw drops
    yaw = decode_frame(sent[-1]).yaw  # 20 degrees as the wire carries it
    assert heads[-1][0] == "Head" and heads[-1][4:] == pytest.approx(head_rotation_unity(yaw, 0, 0), abs=1e-6)
