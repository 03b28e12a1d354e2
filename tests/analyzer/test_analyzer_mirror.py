"""analyzer.mirror: a still read as it is and mirrored, the two readings averaged."""

import csv

import cv2
import numpy as np
import pytest

from analyzer.landmarker_output import LandmarkerOutput
from analyzer.mirror import (BLENDSHAPE_PARTNERS, MirroringTracker, averaged, landmark_partners, unmirrored)
from analyzer.tracker import BLENDSHAPE_NAMES, FaceTracker
from analyzer_helpers import asset


def test_landmark_partners_pair_the_two_halves_of_the_face():
    p = landmark_partners()
    assert len(p) == 478 and np.array_equal(p[p], np.arange(478))  # each pair both ways
    assert p[33] == 263 and p[133] == 362  # outer and inner eye corners
    assert p[61] == 291  # mouth corners
    assert p[468] == 473  # pupil centres
    assert p[1] == 1 and p[152] == 152  # nose tip and chin: on the midline


def test_blendshape_partners_swap_sides_and_keep_the_middle():
    name = lambda i: BLENDSHAPE_NAMES[i]  # noqa: E731
    by = {n: name(BLENDSHAPE_PARTNERS[i]) for i, n in enumerate(BLENDSHAPE_NAMES)}
    assert by["eyeBlinkLeft"] == "eyeBlinkRight" and by["mouthSmileRight"] == "mouthSmileLeft"
    assert by["jawLeft"] == "jawRight" and by["mouthLeft"] == "mouthRight"  # a sideways move changes side too
    assert by["jawOpen"] == "jawOpen" and by["browInnerUp"] == "browInnerUp" and by["_neutral"] == "_neutral"


def test_unmirrored_twice_is_the_reading_itself():
    rng = np.random.default_rng(0)
    out = LandmarkerOutput(rng.random((478, 3)), rng.random(52).astype(np.float32), np.eye(4))
    back = unmirrored(unmirrored(out))
    np.testing.assert_allclose(back.normalized, out.normalized, atol=1e-15)
    np.testing.assert_array_equal(back.blendshapes, out.blendshapes)
    np.testing.assert_array_equal(back.transform, out.transform)


def test_averaged_is_the_mean_or_whichever_found_a_face():
    a = LandmarkerOutput(np.zeros((478, 3)), np.zeros(52, np.float32), None)
    b = LandmarkerOutput(np.ones((478, 3)), np.ones(52, np.float32), None)
    m = averaged(a, b)
    np.testing.assert_allclose(m.normalized, 0.5)
    np.testing.assert_allclose(m.blendshapes, 0.5)
    assert averaged(a, None) is a and averaged(None, b) is b and averaged(None, None) is None


@pytest.fixture(scope="module")
def readings():
    image = cv2.imread(str(asset("single_face.jpg")))
    with FaceTracker(video=False, blendshapes=True, transform=False) as plain:
        once = plain.track(image)
        once_flipped = plain.track(cv2.flip(image, 1))
    with MirroringTracker(FaceTracker(video=False, blendshapes=True, transform=False)) as twice:
        both = twice.track(image)
        both_flipped = twice.track(cv2.flip(image, 1))
    return image, once, once_flipped, both, both_flipped


def test_the_mirror_image_s_reading_mapped_back_lands_on_the_same_face(readings):
    image, once, once_flipped, _, _ = readings
    back = unmirrored(LandmarkerOutput(once_flipped.normalized, once_flipped.blendshapes, None))
    gap_px = np.abs(back.normalized[:, :2] - once.normalized[:, :2]) * np.array(once.size)
    assert np.median(gap_px) < 2.0  # the same points of the face, within the landmarker's own noise
    smile = BLENDSHAPE_NAMES.index("mouthSmileLeft")
    assert abs(back.blendshapes[smile] - once.blendshapes[smile]) < 0.2


def test_a_still_and_its_mirror_image_give_mirror_readings(readings):
    """Both are read the same two ways, so the averaged readings are exact mirrors of each other."""
    _, once, _, both, both_flipped = readings
    back = unmirrored(LandmarkerOutput(both_flipped.normalized, both_flipped.blendshapes, None))
    np.testing.assert_allclose(back.normalized, both.normalized, atol=1e-6)
    np.testing.assert_allclose(back.blendshapes, both.blendshapes, atol=1e-6)
    assert both.size == once.size and not np.allclose(both.normalized, once.normalized)  # not the plain reading


def test_mirroring_needs_an_image_mode_tracker():
    with FaceTracker(video=True, blendshapes=False, transform=False) as video:
        with pytest.raises(ValueError, match="stills"):
            MirroringTracker(video)


def test_stills_are_read_mirrored_when_asked(tmp_path):
    from test_analyzer_cli import run_cli

    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / "face.jpg").write_bytes(asset("single_face.jpg").read_bytes())
    rows = {}
    for name, extra in (("mirrored", ("--mirror",)), ("plain", ())):
        proc = run_cli(str(folder), "--stills", "--csv", str(tmp_path / f"{name}.csv"), "--quiet", *extra)
        assert proc.returncode == 0, proc.stderr
        [rows[name]] = list(csv.DictReader((tmp_path / f"{name}.csv").open()))
    assert rows["mirrored"].keys() == rows["plain"].keys()
    assert rows["mirrored"]["fap_53"] != rows["plain"]["fap_53"]
    assert float(rows["mirrored"]["p_happiness"]) > 0.5 and float(rows["plain"]["p_happiness"]) > 0.5  # a smile both ways


def test_mirror_without_stills_is_refused_in_one_line():
    from test_analyzer_cli import assert_one_line_error, run_cli

    proc = run_cli(str(asset("single_face.mp4")), "--mirror", "--max-frames", "2")
    assert proc.returncode == 2
    assert_one_line_error(proc, "--mirror", "needs --stills")
