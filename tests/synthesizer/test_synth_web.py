"""The browser viewer: its HTTP files, its WebSocket (a real client), and the page in Debian's chromium."""

from __future__ import annotations

import json
import socket
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from lab.browser import CHROMIUM, launch
from protocol.frame import decode_frame, encode_frame
from protocol.header import SessionHeader
from protocol.reply import Accept
from synth_helpers import open_session, read_reply, wait_for
from synthesizer.web import files
from synthesizer.web.server import _Viewer

needs_three = pytest.mark.skipif(not (files.THREE_DIR / "build" / "three.module.js").is_file(),
                                 reason="three.js (npm) is not installed: make setup runs npm ci in synthesizer/web")
needs_chromium = pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                    reason="Debian chromium is not installed (make setup installs it)")


@pytest.fixture
def web(tmp_path):
    from synthesizer.server import run_in_thread
    port, stop = run_in_thread(tmp_path / "out", port=0, width=160, height=120, idle_timeout=20, workers="thread",
                               web=("127.0.0.1", 0))
    yield port, stop.server.web_port, stop
    stop()


def get(port: int, path: str) -> tuple[int, bytes, str]:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=20) as r:
            return r.status, r.read(), r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as e:
        return e.code, b"", ""


@needs_three
def test_the_page_and_only_its_files_are_served(web):
    _, wport, _ = web
    status, page, kind = get(wport, "/")
    assert status == 200 and kind.startswith("text/html") and b"importmap" in page and b"/app/viewer.js" in page
    for path in ("/app/viewer.js", "/app/wire.js", "/vendor/three/build/three.module.js",
                 "/vendor/three/build/three.core.js", "/vendor/three/examples/jsm/loaders/GLTFLoader.js"):
        status, body, kind = get(wport, path)
        assert (status, kind.split(";")[0]) == (200, "text/javascript") and body, path
    status, glb, kind = get(wport, "/avatar.glb")
    assert status == 200 and glb[:4] == b"glTF" and kind == "model/gltf-binary"
    assert get(wport, "/sessions.json")[1] == b"[]"
    for path in ("/vendor/three/package.json", "/app/%2e%2e/server.py", "/vendor/three/build/../../../server.py",
                 "/app/../files.py", "/etc/passwd", "/vendor/three/src/Three.js"):
        assert get(wport, path)[0] == 404, path


def _recv(ws, want):
    """The next message satisfying want(message) (others, e.g. session lists, are skipped)."""
    while True:
        message = ws.recv(timeout=20)
        if want(message):
            return message


def _is(kind):
    return lambda m: isinstance(m, str) and json.loads(m)["type"] == kind


@needs_three
def test_websocket_forwards_the_header_and_every_frame_in_order(web, fingerprint):
    from websockets.sync.client import connect
    port, wport, stop = web
    header = SessionHeader(30.0, fingerprint, session_name="ws")
    sent = [encode_frame(np.eye(6)[i % 6] + 0.1, yaw=i, pitch=-i, roll=0.5 * i) for i in range(40)]
    with connect(f"ws://127.0.0.1:{wport}/ws") as ws:
        assert json.loads(ws.recv(timeout=20)) == {"type": "sessions", "sessions": []}
        sock, _ = open_session(port, fingerprint, name="ws")  # sends `header`, reads the reply
        listed = json.loads(_recv(ws, lambda m: _is("sessions")(m) and json.loads(m)["sessions"]))["sessions"]
        assert [(s["name"], s["fps"]) for s in listed] == [("ws", 30.0)]
        ws.send(json.dumps({"watch": listed[0]["id"], "seq": 7}))
        assert json.loads(_recv(ws, _is("watching"))) == {"type": "watching", "session": listed[0]["id"], "seq": 7}
        assert ws.recv(timeout=20) == header.encode()  # the header exactly as the analyzer sent it
        sock.sendall(b"".join(sent))
        got = {}
        while len(got) < len(sent):
            message = _recv(ws, lambda m: isinstance(m, bytes))
            first = int.from_bytes(message[:4], "little")
            for k in range(0, len(message) - 4, 9):
                got[first + k // 9] = message[4 + k:13 + k]
        assert [got[i] for i in range(len(sent))] == sent
        sock.close()
        ended = json.loads(_recv(ws, _is("ended")))
        assert ended["session"] == listed[0]["id"] and "peer closed" in ended["reason"]
        assert json.loads(_recv(ws, _is("sessions")))["sessions"] == []


@needs_three
def test_websocket_answers_bad_requests_and_serves_on(web):
    from websockets.sync.client import connect
    _, wport, _ = web
    with connect(f"ws://127.0.0.1:{wport}/ws") as ws:
        for bad in ("not json", json.dumps([1]), json.dumps({"watch": 3}), json.dumps({"watch": "nobody"})):
            ws.send(bad)
            assert json.loads(_recv(ws, _is("error")))["message"]
    assert get(wport, "/sessions.json")[0] == 200


def test_a_slow_page_loses_the_oldest_frames_never_the_order():
    viewer = _Viewer(connection=None, backlog=30)
    for i in range(50):
        viewer.queue_frame(i, bytes([i]) * 9)
    viewer.queue_control("ended")
    messages = viewer.next_messages()
    assert viewer.dropped == 20
    assert messages[1] == "ended"  # after the frames queued before it
    assert int.from_bytes(messages[0][:4], "little") == 20 and messages[0][4:] == b"".join(
        bytes([i]) * 9 for i in range(20, 50))
    viewer.queue_frame(60, b"a" * 9)
    viewer.queue_frame(62, b"b" * 9)  # a gap starts a new message
    assert [m[:4] for m in viewer.next_messages()] == [(60).to_bytes(4, "little"), (62).to_bytes(4, "little")]


def test_serve_web_without_three_is_one_line(tmp_path, monkeypatch, capsys):
    from synthesizer.__main__ import main
    monkeypatch.setattr(files, "THREE_DIR", tmp_path / "nothing")
    code = main(["serve", "--listen", "127.0.0.1:0", "--out", str(tmp_path / "out"), "--web", "127.0.0.1:0",
                 "--workers", "thread"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "make setup" in err[0]


def test_web_flag_and_environment(monkeypatch):
    from synthesizer.__main__ import build_parser
    monkeypatch.setenv("NINEBYTE_WEB", "0.0.0.0:8765")
    args = build_parser().parse_args(["serve", "--out", "x"])
    assert args.web == ("0.0.0.0", 8765)
    assert build_parser().parse_args(["serve", "--out", "x", "--web", "9000"]).web == ("127.0.0.1", 9000)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["serve", "--out", "x", "--web", "host:port"])


# ---------------------------------------------------------------------------------------- the page

FRAMES = [  # dominant expressions at their apex and half way, the head turned every way
    encode_frame([0.05, 0, 0, 0, 0.15, 0.8], 20, -10, 5),
    encode_frame([0.9, 0.02, 0.02, 0.02, 0.02, 0.02], -30, 15, -8),
    encode_frame([0.02, 0.5, 0.3, 0.1, 0.05, 0.03], 0, 40, 0),
    encode_frame([0.02, 0.02, 0.02, 0.04, 0.85, 0.05], 60, 0, -25),
]


LAYERED = [encode_frame([0.1, 0.1, 0.1, 0.1, 0.1, 0.5], 5, 5, 5) + bytes([80, 180, 40, 255, 127, 20, 240])]


def python_pose(raw: bytes, residual=None):
    """The frame as the synthesizer's render path decodes and poses it: (frame, posed vertices)."""
    from synthesizer.pipeline import FaceAnimator
    animator = FaceAnimator()
    f = decode_frame(raw, residual=residual)
    return f, animator.pose(animator.frame_fap_values(f), f.yaw, f.pitch, f.roll)[0]  # the layer laid over the BN


def drawn_error(page, expected, animator) -> float:
    """Largest distance (cm) between the page's drawn vertices and the synthesizer's."""
    from synthesizer.gltf_export import parts
    drawn = page.evaluate("() => ninebyte.posedVertices()")
    return max(float(np.abs(np.asarray(drawn[part.name]).reshape(-1, 3) - expected[part.vertices]).max())
               for part in parts(animator.face, animator.rig))


@needs_three
@needs_chromium
def test_the_page_rebuilds_and_draws_a_streamed_session_as_the_synthesizer_does(web, fingerprint, tmp_path):
    from playwright.sync_api import sync_playwright
    from synthesizer.pipeline import FaceAnimator
    port, wport, stop = web
    animator = FaceAnimator()
    face_size = float(np.ptp(animator.face.vertices[animator.face.face_vertices], axis=0).max())
    sockets = []
    with sync_playwright() as p:
        browser = launch(p)  # WebGL on Mesa's llvmpipe, as the bench draws it
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 620})
            page.goto(f"http://127.0.0.1:{wport}/", timeout=30000)
            page.wait_for_function("() => window.ninebyte && window.ninebyte.ready", timeout=60000)
            sockets.append(open_session(port, fingerprint, name="first")[0])
            assert wait_for(lambda: page.evaluate("() => ninebyte.session") is not None)
            sock = open_session(port, fingerprint, name="second")[0]  # `/` follows the newest
            sockets.append(sock)
            page.wait_for_function("() => ninebyte.header && ninebyte.header.sessionName === 'second'", timeout=30000)
            worst, sums = 0.0, set()
            for i, raw in enumerate(FRAMES):
                sock.sendall(raw)
                page.wait_for_function(f"() => ninebyte.last && ninebyte.last.index === {i}", timeout=30000)
                worst = max(worst, drawn_error(page, python_pose(raw)[1], animator))
                pixels = page.evaluate("() => ninebyte.readPixels()")
                assert (pixels["width"], pixels["height"]) == (640, 480) and pixels["face"] > 0.15
                sums.add(pixels["sum"])
                page.screenshot(path=str(tmp_path / f"frame{i}.png"))
            assert worst <= 1e-4 * face_size, f"vertices differ by {worst} cm (face {face_size:.1f} cm)"
            assert len(sums) == len(FRAMES)  # every frame drew a different picture
            state = page.evaluate("() => ({frames: ninebyte.frames, bytes: ninebyte.bytes, error: ninebyte.error})")
            header = SessionHeader(30.0, fingerprint, session_name="second").encode()
            assert state == {"frames": len(FRAMES), "bytes": len(header) + len(FRAMES) * (4 + 9), "error": None}
            layered = socket.create_connection(("127.0.0.1", port), timeout=20)  # 9 + 7 bytes a frame
            sockets.append(layered)
            layered.sendall(SessionHeader.with_residual(1, 7, fps=30.0, model_fingerprint=fingerprint,
                                                        session_name="layered").encode())
            assert isinstance(read_reply(layered), Accept)
            page.wait_for_function("() => ninebyte.header && ninebyte.header.sessionName === 'layered'", timeout=30000)
            layered.sendall(LAYERED[0])
            page.wait_for_function("() => ninebyte.last && ninebyte.last.index === 0", timeout=30000)
            frame, expected = python_pose(LAYERED[0], residual=(1, 7))
            assert drawn_error(page, expected, animator) <= 1e-4 * face_size
            got = page.evaluate("() => ninebyte.last.residual.values")
            assert got == pytest.approx(list(frame.residual.values))  # None where not measured
            page.click("#sessions button[data-session$='first']")  # the list picks another session
            page.wait_for_function("() => ninebyte.session.endsWith('first') && ninebyte.frames === 0")
            assert not page.is_checked("#follow")
        finally:
            browser.close()
            for s in sockets:
                s.close()
