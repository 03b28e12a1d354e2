"""The face landmarker is imported without MediaPipe's other tasks, and the whole package is still
there, the same objects, for any code that asks for it afterwards."""

import subprocess
import sys
from pathlib import Path

from analyzer.landmarker_import import MODULES, landmarker_modules

ROOT = Path(__file__).resolve().parents[2]


def _fresh_python(code: str) -> list[str]:
    """``code`` run in an interpreter of its own (this one may have imported mediapipe already)."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                         cwd=ROOT)
    return out.stdout.split()


def test_tracking_imports_none_of_the_other_tasks_and_the_package_still_works_after():
    loaded = _fresh_python("""
import sys, cv2
from analyzer.tracker import FaceTracker
with FaceTracker(video=True) as tracker:
    found = tracker.track(cv2.imread(".assets/single_face.jpg"), 0.0) is not None
print(found, tracker._reader is not None)
print(*(name in sys.modules for name in ("matplotlib", "sounddevice", "mediapipe.tasks.python.audio",
                                         "mediapipe.tasks.python.vision.drawing_utils")))
import mediapipe
from analyzer.landmarker_import import landmarker_modules
mp = landmarker_modules()
print(mediapipe.Image is mp.image.Image, mediapipe.tasks.vision.FaceLandmarker is mp.face_landmarker.FaceLandmarker,
      mediapipe.tasks.BaseOptions is mp.base_options.BaseOptions, mediapipe.tasks.vision.RunningMode.VIDEO is
      mp.running_mode.VisionTaskRunningMode.VIDEO)
print("mediapipe.tasks.python.vision.drawing_utils" in sys.modules)
""")
    assert loaded[:2] == ["True", "True"]  # a face found, read through the C struct
    assert loaded[2:6] == ["False"] * 4  # none of what the package's __init__ modules import
    assert loaded[6:10] == ["True"] * 4  # `import mediapipe` afterwards: its usual API, the same classes
    assert loaded[10] == "True"  # ... because its __init__ modules ran when it was first used


def test_with_mediapipe_already_imported_the_modules_are_its_own():
    import mediapipe
    from mediapipe.tasks.python import vision

    mp = landmarker_modules()
    assert set(vars(mp)) == set(MODULES)
    assert mp.image.Image is mediapipe.Image
    assert mp.face_landmarker.FaceLandmarker is vision.FaceLandmarker
    assert all(sys.modules[name] is getattr(mp, key) for key, name in MODULES.items())
