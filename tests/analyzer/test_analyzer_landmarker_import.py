"""The face landmarker is imported without MediaPipe's other tasks, and the whole package is still
there, the same objects, for any code that asks for it afterwards; with another layout of its modules,
its public API serves."""

import subprocess
import sys
from pathlib import Path

from analyzer.landmarker_import import landmarker_api

ROOT = Path(__file__).resolve().parents[2]
NAMES = ("Image", "ImageFormat", "FaceLandmarker", "FaceLandmarkerOptions", "RunningMode", "BaseOptions")

# In a fresh interpreter: a tracker on the sample photo, then what is loaded, then mediapipe's own API.
TRACK_THEN_IMPORT = """
import sys, cv2
from analyzer.tracker import FaceTracker
with FaceTracker(video=True) as tracker:
    found = tracker.track(cv2.imread(".assets/single_face.jpg"), 0.0) is not None
print(found, tracker._reader is not None)
print(*(name in sys.modules for name in ("matplotlib", "sounddevice", "mediapipe.tasks.python.audio",
                                         "mediapipe.tasks.python.vision.drawing_utils")))
import mediapipe
from analyzer.landmarker_import import landmarker_api
mp = landmarker_api()
print(mediapipe.Image is mp.Image, mediapipe.tasks.vision.FaceLandmarker is mp.FaceLandmarker,
      mediapipe.tasks.BaseOptions is mp.BaseOptions, mediapipe.tasks.vision.RunningMode is mp.RunningMode)
print("mediapipe.tasks.python.vision.drawing_utils" in sys.modules)
"""


def _fresh_python(code: str) -> list[str]:
    """``code`` run in an interpreter of its own (this one may have imported mediapipe already)."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                         cwd=ROOT)
    return out.stdout.split()


def test_tracking_imports_none_of_the_other_tasks_and_the_package_still_works_after():
    loaded = _fresh_python(TRACK_THEN_IMPORT)
    assert loaded[:2] == ["True", "True"]  # a face found, read through the C struct
    assert loaded[2:6] == ["False"] * 4  # none of what the package's __init__ modules import
    assert loaded[6:10] == ["True"] * 4  # `import mediapipe` afterwards: its usual API, the same classes
    assert loaded[10] == "True"  # ... because its __init__ modules ran when it was first used


def test_another_layout_of_mediapipe_is_read_through_its_public_api():
    moved = ('from analyzer import landmarker_import\n'
             'landmarker_import.MODULES["image"] = "mediapipe.tasks.python.vision.core.no_such_image"\n')
    loaded = _fresh_python(moved + TRACK_THEN_IMPORT)
    assert loaded[:2] == ["True", "True"]  # the same tracking, the C struct read as before
    assert loaded[2:6][-1] == "True"  # mediapipe imported whole: its drawing utilities with it
    assert loaded[6:10] == ["True"] * 4


def test_with_mediapipe_already_imported_the_names_are_its_own():
    import mediapipe
    from mediapipe.tasks.python import BaseOptions, vision

    mp = landmarker_api()
    assert set(vars(mp)) == set(NAMES)
    assert mp.Image is mediapipe.Image and mp.ImageFormat is mediapipe.ImageFormat
    assert mp.FaceLandmarker is vision.FaceLandmarker and mp.FaceLandmarkerOptions is vision.FaceLandmarkerOptions
    assert mp.RunningMode is vision.RunningMode and mp.BaseOptions is BaseOptions
