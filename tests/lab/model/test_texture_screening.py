"""The texture screening measures the skin where its boxes say, whatever the photo's scale and roll."""

import cv2
import numpy as np

from lab.model.texture_screening import REGIONS, aligned, texture

EYE_DISTANCE = 64.0


def _face(rng, stripes=0.0):
    """A 400x400 photo of smooth noise (over level stripes of contrast ``stripes``: skin whose gradient
    has a direction) and 478 landmarks in it, the eyes level 100 px apart."""
    noise = cv2.GaussianBlur(rng.uniform(0, 255, (400, 400)).astype(np.float32), (0, 0), 3.0)
    img = noise + stripes * np.sin(np.arange(400, dtype=np.float32) / 3.0)[:, None]
    pixels = np.zeros((478, 3))
    pixels[:, :2] = rng.uniform(120, 280, (478, 2))
    for i, x in ((33, 130), (133, 170), (362, 230), (263, 270)):
        pixels[i, :2] = (x, 170)
    for i, xy in {9: (200, 150), 168: (200, 175), 6: (200, 200), 234: (110, 230), 454: (290, 230)}.items():
        pixels[i, :2] = xy
    return img, pixels


def _turned(img, pixels, degrees, scale):
    m = cv2.getRotationMatrix2D((200.0, 200.0), degrees, scale)
    moved = pixels.copy()
    moved[:, :2] = pixels[:, :2] @ m[:, :2].T + m[:, 2]
    return cv2.warpAffine(img, m, (400, 400), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), moved


def test_texture_is_the_same_for_a_turned_and_scaled_photo(rng):
    img, pixels = _face(rng, stripes=40.0)
    plain = texture(*aligned(img, pixels, EYE_DISTANCE), EYE_DISTANCE)
    turned = texture(*aligned(*_turned(img, pixels, 35.0, 1.3), EYE_DISTANCE), EYE_DISTANCE)
    assert plain.shape == (len(REGIONS),) and np.all(np.isfinite(plain))
    assert np.max(np.abs(plain - turned)) < 0.1


def test_furrows_across_the_nasal_root_raise_its_across_measure_only():
    img, pixels = _face(np.random.default_rng(1))
    wrinkled = img.copy()
    wrinkled[178:198:4, 188:212] += 60.0  # lines across the nasal root, between landmarks 168 and 6
    names = [r[0] for r in REGIONS]
    before = texture(*aligned(img, pixels, EYE_DISTANCE), EYE_DISTANCE)
    after = texture(*aligned(wrinkled, pixels, EYE_DISTANCE), EYE_DISTANCE)
    gain = dict(zip(names, after - before))
    assert gain["nasal root, across"] > 0.3
    assert gain["nasal root, across"] > 2 * gain["glabella, vertical furrows"]
