"""The server process never draws: a session rendered by its process workers leaves the server
without the face, the mesh tools, GL, the video encoder or OpenCV (they load in the workers)."""

import subprocess
import sys

from protocol.asset_dir import PROJECT_ROOT

HEAVY = ("trimesh", "networkx", "scipy", "moderngl", "av", "cv2", "matplotlib", "PIL")

SESSION = f"""
import socket, sys, tempfile, time
from protocol.frame import encode_frame
from protocol.header import SessionHeader
from synthesizer.default_model import default_fingerprint
from synthesizer.server import run_in_thread

port, stop = run_in_thread(tempfile.mkdtemp(), port=0, width=96, height=72, workers="process", render_workers=1)
with socket.create_connection(("127.0.0.1", port), timeout=30) as sock:
    sock.sendall(SessionHeader(30.0, default_fingerprint(), session_name="lean").encode())
    sock.recv(64)  # the reply
    sock.sendall(b"".join(encode_frame([1 / 6] * 6, yaw=k, pitch=0.0, roll=0.0) for k in range(5)))
stats = stop()
print(stats["sessions"][0]["frames"])
print(" ".join(sorted({{m.split(".")[0] for m in sys.modules}} & set({HEAVY!r}))))
"""


def test_a_session_rendered_by_process_workers_loads_no_renderer_into_the_server():
    out = subprocess.run([sys.executable, "-c", SESSION], cwd=PROJECT_ROOT, capture_output=True, text=True,
                         timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    frames, heavy = (out.stdout.splitlines() + ["", ""])[:2]
    assert frames == "5"  # the session was rendered, by the worker
    assert heavy == ""  # and nothing of the renderer came into the server
