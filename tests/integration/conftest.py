"""Fixtures for the loopback tests: the synthesizer as a child process, sample clips."""

from __future__ import annotations

import signal
from pathlib import Path

import cv2
import pytest

from analyzer.sources import read_video_frames
from loopback_helpers import Synthesizer, free_port
from lab.assets import asset_path


@pytest.fixture
def synthesizer_factory(tmp_path):
    started: list[Synthesizer] = []

    def make(port: int | None = None, out: Path | None = None, **kw) -> Synthesizer:
        s = Synthesizer(out or tmp_path / "sessions", port or free_port(), **kw)
        started.append(s)
        return s.start()

    yield make
    for s in started:
        s.stop(signal.SIGKILL, timeout=10)


@pytest.fixture(scope="session")
def sample_clip() -> Path:
    return asset_path("single_face.mp4")


@pytest.fixture(scope="session")
def long_clip(tmp_path_factory, sample_clip) -> Path:
    """The sample clip eight times over (576 frames: 19 s at its 30 fps, about a minute paced at 10 fps),
    for a session that must outlive a server restart even on a loaded machine (start-up of the second
    server plus up to 5 s of reconnect backoff)."""
    cap = cv2.VideoCapture(str(sample_clip))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    cap.release()
    frames = read_video_frames(sample_clip)
    path = tmp_path_factory.mktemp("clips") / "long.mp4"
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for _ in range(8):
        for img in frames:
            writer.write(img)
    writer.release()
    return path
