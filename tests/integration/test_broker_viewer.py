"""The browser viewer watching a session through the broker's WebSocket listener (Debian's chromium,
nats.ws from npm): the page served by one synthesizer, the session taken by it from the broker,
published by the analyzer's own publisher, its frames read by the page straight from the broker."""

from __future__ import annotations

import re
import signal
from pathlib import Path

import numpy as np
import pytest

from broker_helpers import BrokerSynthesizer, NatsServer, needs_nats
from lab.browser import CHROMIUM, launch
from loopback_helpers import free_port
from protocol import broker
from protocol.broker import parse_broker_url
from protocol.frame import decode_frame, encode_frame
from protocol.header import SessionHeader
from protocol.model import load_default_model
from synthesizer.web import files

needs_page = pytest.mark.skipif(
    not (files.NATS_WS_DIR / "esm" / "nats.js").is_file() or not Path(CHROMIUM).exists(),
    reason="nats.ws and three.js (npm ci in synthesizer/web) and Debian chromium are installed by make setup")

FRAMES = [encode_frame([0.05, 0, 0, 0, 0.15, 0.8], 20, -10, 5), encode_frame([0.9, 0.02, 0.02, 0.02, 0.02, 0.02], -30, 15, -8),
          encode_frame([0.02, 0.5, 0.3, 0.1, 0.05, 0.03], 0, 40, 0)]


def test_the_page_s_subjects_are_protocol_broker_s():
    js = (files.STATIC_DIR / "transport.js").read_text()
    assert "`ninebyte.session.${id}`" in js and broker.SessionSubjects("x").session == "ninebyte.session.x"
    for name in ("LIVE_OPENED", "LIVE_CLOSED", "LIVE_LIST"):
        assert f"'{getattr(broker, name)}'" in js, name
    assert re.search(r"0x46 && data\.length > 5", js) and broker.FRAMES_TAG == b"\x46" and broker.END_TAG == b"\x45"


@needs_nats
@needs_page
def test_the_page_watches_a_session_through_the_broker(tmp_path):
    from playwright.sync_api import sync_playwright

    from analyzer.publisher import BrokerPublisher

    nats = NatsServer(tmp_path / "nats", websocket=True).start()
    web_port = free_port()
    synth = BrokerSynthesizer(nats, tmp_path / "out", ["--web", f"127.0.0.1:{web_port}", "--workers", "thread"])
    header = SessionHeader(30.0, load_default_model().fingerprint, session_name="viewer")
    publisher = None
    try:
        synth.start()
        with sync_playwright() as p:
            browser = launch(p)
            try:
                page = browser.new_page()
                page.goto(f"http://127.0.0.1:{web_port}/?nats={nats.ws_url}", timeout=30000)
                page.wait_for_function("() => window.ninebyte && window.ninebyte.ready", timeout=60000)
                publisher = BrokerPublisher(parse_broker_url(nats.url), header).start()
                assert publisher.wait_streaming(20)
                page.wait_for_function("() => ninebyte.header && ninebyte.header.sessionName === 'viewer'", timeout=30000)
                assert page.evaluate("() => ninebyte.session") == publisher.session_ids[0]
                for i, raw in enumerate(FRAMES):
                    publisher.submit(raw)
                    page.wait_for_function(f"() => ninebyte.last && ninebyte.last.index === {i}", timeout=30000)
                    last = page.evaluate("() => ({p: ninebyte.last.probabilities, yaw: ninebyte.last.yaw})")
                    f = decode_frame(raw)
                    assert np.allclose(last["p"], f.probabilities) and last["yaw"] == pytest.approx(f.yaw)
                    assert page.evaluate("() => ninebyte.readPixels()")["face"] > 0.15
                page.screenshot(path=str(tmp_path / "through_the_broker.png"))
                state = page.evaluate("() => ({frames: ninebyte.frames, bytes: ninebyte.bytes, error: ninebyte.error})")
                # the header from the renderers' list, then one 'F' message (1 + 4 bytes) per frame
                assert state == {"frames": len(FRAMES), "bytes": len(header.encode()) + len(FRAMES) * (5 + 9),
                                 "error": None}
                publisher.close()
                publisher = None
                # the end reached the page, and the session left the renderers' list
                page.wait_for_function("() => ninebyte.session === null && ninebyte.sessions.length === 0",
                                       timeout=30000)
            finally:
                browser.close()
    finally:
        if publisher is not None:
            publisher.close()
        synth.stop(signal.SIGKILL, timeout=10)
        nats.stop(signal.SIGKILL)
