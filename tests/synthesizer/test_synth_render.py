"""Rendered pixels: the face is there, the mouth changes with happiness, the head turns with yaw."""

from __future__ import annotations

import numpy as np
import pytest

from synthesizer.pipeline import FrameRenderer
from synthesizer.renderer import BACKGROUND

W, H = 160, 120
NEUTRAL = np.full(6, 1 / 6)
HAPPY = np.array([1.0, 0, 0, 0, 0, 0])


@pytest.fixture(scope="module")
def renderer():
    r = FrameRenderer(W, H)
    yield r
    r.close()


def _face_mask(image: np.ndarray) -> np.ndarray:
    bg = np.array(BACKGROUND) * 255
    return np.abs(image.astype(float) - bg).sum(axis=2) > 40


def _skin(image: np.ndarray) -> np.ndarray:
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return (r > 120) & (r > g + 15) & (g > b) & (b > 60)


def test_neutral_frame_shows_a_face(renderer):
    image = renderer.render(NEUTRAL)
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    centre = image[H // 4: 3 * H // 4, W // 3: 2 * W // 3]
    assert _skin(centre).mean() > 0.6  # mostly skin in the middle
    corners = np.concatenate([image[:5, :5].reshape(-1, 3), image[:5, -5:].reshape(-1, 3)])
    assert np.allclose(corners, np.array(BACKGROUND) * 255, atol=4)  # background outside the face
    # Eyes: dark pupils in the upper half, on both sides of the midline.
    upper = image[: H // 2].astype(int).sum(axis=2)
    assert upper[:, : W // 2].min() < 150 and upper[:, W // 2:].min() < 150


def test_mouth_region_changes_between_neutral_and_happiness(renderer):
    neutral, happy = renderer.render(NEUTRAL), renderer.render(HAPPY)
    diff = np.abs(neutral.astype(int) - happy.astype(int)).sum(axis=2)
    mouth = diff[int(H * 0.62): int(H * 0.85), int(W * 0.3): int(W * 0.7)]
    forehead = diff[int(H * 0.1): int(H * 0.22), int(W * 0.4): int(W * 0.6)]
    assert (mouth > 30).mean() > 0.08
    assert mouth.mean() > 4 * forehead.mean() + 1


def test_channel_order_and_size_are_selectable():
    rgb = FrameRenderer(64, 48)
    bgr = FrameRenderer(64, 48, channel_order="bgr")
    try:
        a, b = rgb.render(NEUTRAL), bgr.render(NEUTRAL)
        assert a.shape == (48, 64, 3)
        assert np.abs(a.astype(int) - b[..., ::-1].astype(int)).max() <= 1
    finally:
        rgb.close()
        bgr.close()


def test_head_turns_with_yaw(renderer):
    def centroid_x(image):
        ys, xs = np.nonzero(_face_mask(image))
        return xs.mean()

    frontal = centroid_x(renderer.render(NEUTRAL, 0, 0, 0))
    left = centroid_x(renderer.render(NEUTRAL, 30, 0, 0))
    right = centroid_x(renderer.render(NEUTRAL, -30, 0, 0))
    # yaw > 0 turns the nose toward the face's own left, which the camera sees on the image's right
    assert left > frontal + 3 and right < frontal - 3


def test_the_opened_jaw_shows_the_mouth_inside(renderer):
    closed = renderer.render_faps({}, 0, 0, 0)
    opened = renderer.render_faps({3: 1200.0}, 0, 0, 0)
    mouth = (slice(int(H * 0.62), int(H * 0.85)), slice(int(W * 0.4), int(W * 0.6)))

    def dark_red(image):
        r, g, b = (image[mouth][..., i].astype(int) for i in range(3))
        return ((r < 110) & (g < 60)).mean()

    assert dark_red(opened) > dark_red(closed) + 0.1


@pytest.mark.parametrize("antialias", ["fxaa", "msaa", "none"])
def test_the_background_keeps_its_colour_in_either_channel_order(antialias):
    """BGR output (what every video and replay gets) must be the RGB image with channels reversed,
    background included, whatever the anti-aliasing."""
    rgb = FrameRenderer(64, 48, antialias=antialias)
    bgr = FrameRenderer(64, 48, antialias=antialias, channel_order="bgr")
    try:
        a, b = rgb.render(NEUTRAL), bgr.render(NEUTRAL)
    finally:
        rgb.close()
        bgr.close()
    expected = np.round(np.array(BACKGROUND) * 255)
    assert np.abs(a[0, 0].astype(int) - expected).max() <= 1
    assert np.abs(b[0, 0, ::-1].astype(int) - expected).max() <= 1
    assert np.abs(a.astype(int) - b[..., ::-1].astype(int)).max() <= 1


def test_a_frame_in_flight_reads_back_what_one_drawn_alone_does():
    """Each frame posed while the one before is drawn (`draw`, then `finish`) gives the images drawn one
    at a time, and the renderer keeps one frame in flight at a time."""
    from protocol.frame import decode_frame
    from synth_helpers import frames

    stream = [decode_frame(raw) for raw in frames(4, yaw_step=6.0)]
    r = FrameRenderer(160, 120, channel_order="bgr")
    try:
        alone = [r.render_frame(f).image for f in stream]
        posed = r.pose_frame(stream[0])
        r.draw(posed)
        with pytest.raises(RuntimeError, match="in flight"):
            r.renderer.draw(posed.vertices, posed.normals)
        overlapped = []
        for f in stream[1:]:
            following = r.pose_frame(f)  # while the rasterizer draws the one before
            overlapped.append(r.finish(posed).image)
            r.draw(following)
            posed = following
        overlapped.append(r.finish(posed).image)
        with pytest.raises(RuntimeError, match="no frame in flight"):
            r.renderer.finish()
        assert r.timer.count["render"] == r.timer.count["deform"] == 2 * len(stream)  # one "render" a frame
    finally:
        r.close()
    assert all(np.array_equal(a, b) for a, b in zip(alone, overlapped))
    assert not np.array_equal(alone[0], alone[-1])  # the head turned: the frames do differ
