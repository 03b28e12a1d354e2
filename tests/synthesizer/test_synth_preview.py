"""The live preview page in a real headless browser (Debian chromium via playwright)."""

from __future__ import annotations

import hashlib
import threading
import time
import urllib.request
from pathlib import Path

import pytest

from lab.browser import CHROMIUM, launch
from synth_helpers import frames, open_session, wait_for


@pytest.fixture
def preview_server(tmp_path):
    from synthesizer.server import run_in_thread
    port, stop = run_in_thread(tmp_path / "out", port=0, width=160, height=120, idle_timeout=5, preview_port=0)
    yield port, stop.server.preview_port, stop
    stop()


class Sender(threading.Thread):
    """Keeps a session alive, one frame every 40 ms, the head turning back and forth."""

    def __init__(self, sock):
        super().__init__(daemon=True)
        self.sock, self.stop = sock, threading.Event()
        self.sent = 0

    def run(self):
        cycle = frames(40, yaw_step=3.0)
        while not self.stop.is_set():
            self.sock.sendall(cycle[self.sent % len(cycle)])
            self.sent += 1
            self.stop.wait(0.04)  # the stream's pace, not a test wait


def test_sessions_json_and_single_frame(preview_server, fingerprint):
    port, preview_port, stop = preview_server
    base = f"http://127.0.0.1:{preview_port}"
    assert urllib.request.urlopen(base + "/sessions.json", timeout=10).read() == b"[]"
    sock, _ = open_session(port, fingerprint, name="jpeg")
    sender = Sender(sock)
    sender.start()
    try:
        assert wait_for(lambda: len(stop.server.preview_hub.sessions()) == 1)
        sid = stop.server.preview_hub.sessions()[0]
        assert wait_for(lambda: stop.server.preview_hub.newest(sid)[1] is not None)
        jpeg = urllib.request.urlopen(f"{base}/frame/{sid}.jpg", timeout=10).read()
        assert jpeg[:2] == b"\xff\xd8"
        page = urllib.request.urlopen(base + "/", timeout=10).read().decode()
        assert "/sessions.json" in page and "/stream/" in page
    finally:
        sender.stop.set()
        sender.join()
        sock.close()


@pytest.mark.skipif(not Path(CHROMIUM).exists(),
                    reason="Debian chromium is not installed (make setup installs it)")
def test_preview_page_shows_changing_frames_in_chromium(preview_server, fingerprint):
    from playwright.sync_api import sync_playwright

    port, preview_port, stop = preview_server
    sock, _ = open_session(port, fingerprint, name="browser")
    sender = Sender(sock)
    sender.start()
    try:
        with sync_playwright() as p:
            browser = launch(p)
            try:
                page = browser.new_page()
                page.goto(f"http://127.0.0.1:{preview_port}/", timeout=30000)
                img = page.wait_for_selector("img.live", timeout=30000)
                page.wait_for_function("() => { const i = document.querySelector('img.live');"
                                       " return i && i.complete && i.naturalWidth > 0; }", timeout=30000)
                assert page.evaluate("() => document.querySelector('img.live').naturalWidth") == 160
                assert "browser" in img.get_attribute("data-session")
                shots = {hashlib.sha256(img.screenshot()).hexdigest()}
                deadline = time.monotonic() + 20
                while len(shots) < 3 and time.monotonic() < deadline:
                    page.wait_for_timeout(150)  # let the next MJPEG parts arrive
                    shots.add(hashlib.sha256(img.screenshot()).hexdigest())
                assert len(shots) >= 3, "the preview image did not change as frames arrived"
            finally:
                browser.close()
    finally:
        sender.stop.set()
        sender.join()
        sock.close()
