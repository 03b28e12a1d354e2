"""analyzer.tight_crops: a still whose face is not found is read again inside a border."""

import cv2
import numpy as np
import pytest

from analyzer.landmarker_output import LandmarkerOutput
from analyzer.pipeline import analyze_stills
from analyzer.tight_crops import MARGIN, with_border, without_border
from analyzer.tracker import FaceTracker, TrackerInput
from analyzer_helpers import asset

# The eye corners: their distance is the scale the landmarks' agreement is judged on.
OUTER_EYES = (33, 263)


def test_the_border_repeats_the_edge_and_is_a_share_of_the_larger_side():
    photo = np.arange(40 * 20 * 3, dtype=np.uint8).reshape(40, 20, 3)
    bordered, border = with_border(photo)
    assert border == round(MARGIN * 40) and bordered.shape == (40 + 2 * border, 20 + 2 * border, 3)
    np.testing.assert_array_equal(bordered[border:-border, border:-border], photo)
    np.testing.assert_array_equal(bordered[0, border:-border], photo[0])  # the top row, repeated
    np.testing.assert_array_equal(bordered[border:-border, 0], photo[:, 0])


def test_without_border_puts_the_bordered_photos_landmarks_back_on_the_photo():
    rng = np.random.default_rng(1)
    w, h, border = 120, 80, 30
    on_photo = rng.random((478, 3))
    # The same points as the landmarker reports them on the bordered picture.
    on_bordered = np.column_stack([(on_photo[:, 0] * w + border) / (w + 2 * border),
                                   (on_photo[:, 1] * h + border) / (h + 2 * border),
                                   on_photo[:, 2] * w / (w + 2 * border)])
    shapes = rng.random(52).astype(np.float32)
    back = without_border(LandmarkerOutput(on_bordered, shapes, np.eye(4)), (w, h), border)
    np.testing.assert_allclose(back.normalized, on_photo, atol=1e-12)
    assert back.blendshapes is shapes


@pytest.fixture(scope="module")
def photo_and_reading():
    image = cv2.imread(str(asset("single_face.jpg")))
    with FaceTracker(video=False, blendshapes=False, transform=False) as tracker:
        return image, tracker.track(image)


def _eye_distance(det) -> float:
    a, b = OUTER_EYES
    return float(np.linalg.norm(det.pixels[a, :2] - det.pixels[b, :2]))


def _tight_crop(image, det, inset: float = 0.15):
    """The photo cut `inset` of the face's size inside the box of its landmarks, and the crop's corner."""
    (x0, y0), (x1, y1) = det.pixels[:, :2].min(axis=0), det.pixels[:, :2].max(axis=0)
    dx, dy = inset * (x1 - x0), inset * (y1 - y0)
    left, top = int(x0 + dx), int(y0 + dy)
    return image[top:int(y1 - dy), left:int(x1 - dx)].copy(), np.array([left, top])


def test_a_face_found_as_it_is_reads_exactly_as_without_the_retry(photo_and_reading):
    image, plain = photo_and_reading
    with FaceTracker(video=False, blendshapes=False, transform=False) as tracker:
        prepared = tracker.prepare(image)
        assert prepared.still is not None
        once = tracker.landmark(TrackerInput(prepared.image, prepared.size))  # no still: no retry
    np.testing.assert_array_equal(once.normalized, plain.normalized)


def test_a_bordered_reading_lands_where_the_plain_one_does(photo_and_reading):
    """The geometry on the landmarker's own reading: the whole photo, read inside a border and mapped back."""
    image, plain = photo_and_reading
    bordered, border = with_border(image)
    with FaceTracker(video=False, blendshapes=False, transform=False) as tracker:
        found = tracker.landmark(TrackerInput(tracker.prepare(bordered).image, (0, 0)))
    h, w = image.shape[:2]
    back = FaceTracker.detection(without_border(found, (w, h), border), (w, h))
    shift = np.linalg.norm(back.pixels[:, :2] - plain.pixels[:, :2], axis=1)
    assert np.median(shift) < 0.02 * _eye_distance(plain)


def test_a_tight_crop_missed_as_it_is_is_found_inside_a_border(photo_and_reading):
    image, plain = photo_and_reading
    crop, corner = _tight_crop(image, plain)
    with FaceTracker(video=False, blendshapes=False, transform=False) as tracker:
        prepared = tracker.prepare(crop)
        assert tracker.landmark(TrackerInput(prepared.image, prepared.size)) is None  # the case being mended
        det = tracker.track(crop)
    assert det is not None and det.size == (crop.shape[1], crop.shape[0])
    inside = det.in_frame()
    shift = np.linalg.norm(det.pixels[:, :2] + corner - plain.pixels[:, :2], axis=1)
    assert inside.sum() > 200 and np.median(shift[inside]) < 0.06 * _eye_distance(plain)


def test_video_frames_are_not_read_again():
    with FaceTracker(video=True, blendshapes=False, transform=False) as tracker:
        blank = np.zeros((96, 96, 3), np.uint8)
        assert tracker.prepare(blank).still is None and tracker.track(blank) is None


def test_the_stills_pipeline_measures_a_tight_crop(tmp_path, photo_and_reading):
    image, plain = photo_and_reading
    cv2.imwrite(str(tmp_path / "tight.png"), _tight_crop(image, plain)[0])
    (result,) = analyze_stills(str(tmp_path), neutral="generic")
    assert result.success and result.faps
