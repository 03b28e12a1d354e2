"""Sources: typed errors at open, name order for folders, live sources drop instead of queueing."""

import threading
import time

import cv2
import numpy as np
import pytest

from analyzer.errors import SourceError
from analyzer.capture import LatestFrameGrabber, Prefetcher
from analyzer.sources import Frame, ImageSource, VideoFileSource, open_source
from analyzer_helpers import asset, wait_for, write_black_png


def test_folder_in_natural_name_order(tmp_path):
    for name in ("img10.png", "img2.png", "img1.png", "notes.txt"):
        if name.endswith(".png"):
            cv2.imwrite(str(tmp_path / name), np.full((8, 8, 3), int(name[3:-4]), np.uint8))
        else:
            (tmp_path / name).write_text("x")
    src = open_source(str(tmp_path))
    assert src.still and [f.name for f in src.frames()] == ["img1.png", "img2.png", "img10.png"]


def test_errors_are_typed(tmp_path):
    with pytest.raises(SourceError, match="no such file"):
        open_source(str(tmp_path / "missing.mp4"))
    (tmp_path / "bad.mp4").write_bytes(b"\x00" * 1000)
    with pytest.raises(SourceError, match="no video stream"):
        open_source(str(tmp_path / "bad.mp4"))
    with pytest.raises(SourceError, match="no such camera"):
        open_source("/dev/video9")
    (tmp_path / "bad.jpg").write_text("no")
    with pytest.raises(SourceError, match="not an image"):
        ImageSource(tmp_path / "bad.jpg")


def test_a_huge_still_in_a_folder_is_skipped_undecoded(tmp_path, caplog):
    write_black_png(tmp_path / "a_huge.png", 12000, 10000)  # 120 Mpx: refused from its header
    cv2.imwrite(str(tmp_path / "b.png"), np.full((8, 8, 3), 7, np.uint8))
    src = open_source(str(tmp_path))
    assert src.size == (8, 8)  # the folder opens on its first readable image
    assert [f.name for f in src.frames()] == ["b.png"]
    assert "a_huge.png: image too large (12000x10000, over 100 megapixels)" in caplog.text



def test_a_still_over_pillow_s_bomb_warning_but_under_our_limit_reads_without_a_warning(tmp_path, monkeypatch):
    """Our size check is the one that counts: Pillow's own warning (from 89 Mpx, here lowered to
    1000 px) would be a stray line on stderr beside our output."""
    import warnings

    from PIL import Image

    from analyzer.sources import read_image

    cv2.imwrite(str(tmp_path / "big.png"), np.full((40, 50, 3), 9, np.uint8))  # 2000 px
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        Image.open(tmp_path / "big.png").close()
        assert any(issubclass(w.category, Image.DecompressionBombWarning) for w in seen)  # Pillow warns ...
        seen.clear()
        image = read_image(tmp_path / "big.png")
    assert image.shape == (40, 50, 3) and (image == 9).all()
    assert not seen  # ... read_image does not let it through


def test_a_folder_s_first_readable_image_is_decoded_once(tmp_path, monkeypatch):
    import analyzer.sources as sources

    cv2.imwrite(str(tmp_path / "a.png"), np.full((8, 8, 3), 1, np.uint8))
    cv2.imwrite(str(tmp_path / "b.png"), np.full((8, 8, 3), 2, np.uint8))
    reads = []
    real = sources.read_image
    monkeypatch.setattr(sources, "read_image", lambda path: reads.append(path.name) or real(path))
    src = open_source(str(tmp_path))
    frames = list(src.frames())
    assert [(f.name, int(f.image[0, 0, 0])) for f in frames] == [("a.png", 1), ("b.png", 2)]
    assert reads == ["a.png", "b.png"]  # a.png at open, not again for its frame
    assert [f.name for f in src.frames()] == ["a.png", "b.png"] and reads[2:] == ["a.png", "b.png"]  # a second pass reads

def test_a_frame_over_4k_is_downscaled_for_the_landmarker_but_reported_in_its_own_pixels():
    from analyzer.tracker import MAX_TRACK_PIXELS, FaceTracker

    face = cv2.imread(str(asset("single_face.jpg")))
    big = cv2.resize(face, None, fx=6, fy=6)  # 11.6 Mpx: over 4K UHD
    assert big.shape[0] * big.shape[1] > MAX_TRACK_PIXELS
    with FaceTracker(video=False, blendshapes=False, transform=False) as tracker:
        small, large = tracker.track(face), tracker.track(big)
    assert small is not None and large is not None
    assert large.size == (big.shape[1], big.shape[0])
    scale = np.median(np.linalg.norm(large.pixels[:, :2] - large.pixels[:, :2].mean(0), axis=1)
                      / np.linalg.norm(small.pixels[:, :2] - small.pixels[:, :2].mean(0), axis=1))
    assert scale == pytest.approx(6.0, rel=0.03)


def test_video_file_reports_its_properties():
    with VideoFileSource(asset("single_face.mp4")) as src:
        frames = list(src.frames())
    assert src.fps == pytest.approx(30.0, abs=0.1)
    assert src.size == (frames[0].image.shape[1], frames[0].image.shape[0])
    assert [f.index for f in frames] == list(range(len(frames)))
    assert frames[10].timestamp_s == pytest.approx(10 / src.fps)


def _video(path, size, frames=3):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, size)
    for i in range(frames):
        writer.write(np.full((size[1], size[0], 3), 40 * i, np.uint8))
    writer.release()
    return path


def test_a_file_up_to_1080p_decodes_on_one_thread_and_a_larger_one_on_ffmpegs(tmp_path):
    small = VideoFileSource(_video(tmp_path / "small.mp4", (640, 480)))
    large_path = _video(tmp_path / "large.mp4", (2048, 1152))
    large = VideoFileSource(large_path)
    plain = cv2.VideoCapture(str(large_path), cv2.CAP_FFMPEG)  # what FFmpeg chooses by itself
    try:
        assert small._cap.get(cv2.CAP_PROP_N_THREADS) == 1
        assert large._cap.get(cv2.CAP_PROP_N_THREADS) == plain.get(cv2.CAP_PROP_N_THREADS)
        assert len(list(small.frames())) == 3 and len(list(large.frames())) == 3  # every frame, either way
    finally:
        plain.release()
        small.close()
        large.close()


def _slow_producer(n, period):
    for i in range(n):
        time.sleep(period)
        yield Frame(np.zeros((2, 2, 3), np.uint8), i, i * period, time.perf_counter())


def test_latest_frame_grabber_keeps_only_the_newest():
    """The camera delivers bursts of ten frames while the consumer is busy (no sleeps: the test
    opens each burst and knows when its last frame is in the grabber's hands)."""
    bursts = 4
    opened = [threading.Event() for _ in range(bursts)]
    handed = [threading.Event() for _ in range(bursts)]

    def camera():
        for b in range(bursts):
            assert opened[b].wait(10)
            for k in range(10):
                yield Frame(np.zeros((2, 2, 3), np.uint8), 10 * b + k, 0.0, time.perf_counter())
            handed[b].set()  # the grabber asked for more: the burst's last frame is its newest

    grabber = LatestFrameGrabber(camera())
    frames = iter(grabber)
    seen, gaps = [], []
    for b in range(bursts):
        opened[b].set()
        assert handed[b].wait(10)
        f = next(frames)
        gaps.append(f.index - (seen[-1] if seen else -1) - 1)
        seen.append(f.index)
        assert f.dropped_before == gaps[-1]  # each frame carries the drops since the last one
    assert list(frames) == []  # the camera ended, so does the grabber
    assert seen == [9, 19, 29, 39]  # the newest of each burst; the last frame is never lost
    assert grabber.dropped == 40 - len(seen) == sum(gaps) == 36
    assert seen == sorted(seen)


def test_prefetcher_is_lossless_and_passes_errors_on():
    def broken():
        yield from _slow_producer(3, 0.0)
        raise SourceError("camera unplugged")

    pf = Prefetcher(broken(), depth=2)
    got = []
    with pytest.raises(SourceError, match="unplugged"):
        for f in pf:
            got.append(f.index)
    assert got == [0, 1, 2]


def test_realtime_file_is_paced_and_live():
    src = VideoFileSource(asset("single_face.mp4"), realtime=True)
    assert src.live
    t0 = time.perf_counter()
    frames = []
    for f in src.frames():
        frames.append(f)
        if len(frames) == 10:
            break
    src.close()
    assert time.perf_counter() - t0 >= 9 / 30 - 0.01  # ten frames take at least nine periods
