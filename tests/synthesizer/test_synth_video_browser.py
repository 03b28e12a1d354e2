"""A replayed video (the sinks' H.264 in fragmented MP4) plays in a real browser to its last frame:
Debian's chromium, headless, counting the frames it presents."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lab.browser import CHROMIUM, launch

FRAMES = 45

# Resolves with what the <video> saw once it ended (or why it could not play).
PAGE = """<video id=v muted src="replay.mp4"></video><script>
window.result = new Promise(done => {
  const v = document.getElementById('v');
  let presented = 0;
  const count = () => { presented++; v.requestVideoFrameCallback(count); };
  v.requestVideoFrameCallback(count);
  v.onended = () => done({presented, decoded: v.getVideoPlaybackQuality().totalVideoFrames,
                          duration: v.duration, at: v.currentTime, width: v.videoWidth, height: v.videoHeight});
  v.onerror = () => done({error: v.error ? v.error.message || String(v.error.code) : 'error'});
  v.play().catch(e => done({error: String(e)}));
});</script>"""


def _replayed_video(folder: Path) -> Path:
    from protocol.frame import encode_frame
    from protocol.header import SessionHeader
    from protocol.recording import RecordingWriter
    from synthesizer.default_model import default_fingerprint
    from synthesizer.replay import render_recording

    rng = np.random.default_rng(5)
    header = SessionHeader(30.0, default_fingerprint(), session_name="browser")
    with RecordingWriter(folder / "replay.nb", header, overwrite=True) as w:
        for p, pose in zip(rng.dirichlet(np.ones(6) * 0.5, FRAMES), rng.uniform(-25, 25, (FRAMES, 3))):
            w.write_frame(encode_frame(p, *pose))
    stats = render_recording(folder / "replay.nb", folder / "replay.mp4", width=320, height=240)
    assert stats["frames"] == FRAMES
    return folder / "replay.mp4"


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium is not installed (make setup installs it)")
def test_chromium_plays_a_replayed_video_to_its_last_frame(tmp_path):
    from playwright.sync_api import sync_playwright

    _replayed_video(tmp_path)
    (tmp_path / "page.html").write_text(PAGE)
    with sync_playwright() as p:
        browser = launch(p)
        try:
            page = browser.new_page()
            page.goto((tmp_path / "page.html").as_uri())
            seen = page.evaluate("window.result")
        finally:
            browser.close()
    assert "error" not in seen, seen
    assert (seen["width"], seen["height"]) == (320, 240)
    # every frame decoded (a busy machine may skip presenting some, so that count only has to move)
    assert seen["decoded"] == FRAMES and seen["presented"] > 0, seen
    assert seen["at"] == seen["duration"] == pytest.approx(FRAMES / 30.0, abs=1e-3), seen
