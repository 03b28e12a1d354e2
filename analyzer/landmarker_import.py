"""MediaPipe's face landmarker imported without the rest of MediaPipe.

``import mediapipe`` runs the package's ``__init__`` modules, and they import every task MediaPipe
ships: the audio tasks with sounddevice, the text tasks, the drawing utilities with
matplotlib.pyplot.  Measured here: ``import mediapipe`` 0.71 s (``python -X importtime``: pyplot
0.41 s, the audio tasks 0.19 s), the landmarker's own modules 0.11 s; the analyzer from start to
exit on a one-frame clip 1.17-1.39 s -> 0.64-0.96 s, its peak memory 189 -> 157 MB (README,
Performance (analyzer)).  MediaPipe has no lighter entry point, so `landmarker_api` makes one:

1. the packages above the landmarker's modules (`SKIPPED_PACKAGES`) are put in ``sys.modules``
   without running their ``__init__`` (a package is found by its ``__path__``, which its spec
   gives without running it);
2. the modules the analyzer uses are imported by their full names; each imports what it needs
   by full name too, none of it through those ``__init__`` modules;
3. each skipped package is then left to `importlib.util.LazyLoader`, which runs its
   ``__init__`` at the first touch of one of its attributes: code in the same process that later
   does ``import mediapipe; mediapipe.Image`` gets the whole package as usual, at its usual cost.

The analyzer holds the names `landmarker_api` returns and never touches the packages, so it never
pays.  When MediaPipe is already imported, the same modules are simply imported; when its modules
are laid out otherwise (another MediaPipe than the pinned one), the names come from its public API,
at the cost of its whole import.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import sys
import threading
from types import ModuleType, SimpleNamespace

log = logging.getLogger(__name__)

# Outermost first: each is found through its parent's __path__.
SKIPPED_PACKAGES = ("mediapipe", "mediapipe.tasks", "mediapipe.tasks.python", "mediapipe.tasks.python.vision")

# The modules the analyzer's names live in (mediapipe 1.2.3's layout).
MODULES = {
    "face_landmarker": "mediapipe.tasks.python.vision.face_landmarker",
    "running_mode": "mediapipe.tasks.python.vision.core.vision_task_running_mode",
    "image": "mediapipe.tasks.python.vision.core.image",
    "base_options": "mediapipe.tasks.python.core.base_options",
}

_lock = threading.Lock()
_api: SimpleNamespace | None = None


def landmarker_api() -> SimpleNamespace:
    """What the tracker uses of MediaPipe, imported once: ``Image``, ``ImageFormat``, ``FaceLandmarker``,
    ``FaceLandmarkerOptions``, ``RunningMode`` and ``BaseOptions``, the objects of its public API."""
    global _api
    with _lock:
        if _api is None:
            try:
                _api = _lean_api()
            except ImportError as exc:
                log.debug("mediapipe's modules are not where %s expects them (%s): importing all of it",
                          __name__, exc)
                _api = _public_api()
        return _api


def _lean_api() -> SimpleNamespace:
    skipped: list[ModuleType] = []
    try:
        if SKIPPED_PACKAGES[0] not in sys.modules:
            _register_unrun(SKIPPED_PACKAGES, skipped)
        m = SimpleNamespace(**{key: importlib.import_module(name) for key, name in MODULES.items()})
    finally:
        for package in skipped:
            _run_on_first_use(package)
    return SimpleNamespace(Image=m.image.Image, ImageFormat=m.image.ImageFormat,
                           FaceLandmarker=m.face_landmarker.FaceLandmarker,
                           FaceLandmarkerOptions=m.face_landmarker.FaceLandmarkerOptions,
                           RunningMode=m.running_mode.VisionTaskRunningMode, BaseOptions=m.base_options.BaseOptions)


def _public_api() -> SimpleNamespace:
    import mediapipe
    from mediapipe.tasks.python import BaseOptions, vision

    return SimpleNamespace(Image=mediapipe.Image, ImageFormat=mediapipe.ImageFormat,
                           FaceLandmarker=vision.FaceLandmarker, FaceLandmarkerOptions=vision.FaceLandmarkerOptions,
                           RunningMode=vision.RunningMode, BaseOptions=BaseOptions)


def _register_unrun(names: tuple[str, ...], packages: list[ModuleType]) -> None:
    """Each package of ``names`` made and put in ``sys.modules`` (and on its parent) without running
    it, and appended to ``packages`` at once (so a failure part way still leaves each one to run)."""
    for name in names:
        spec = importlib.util.find_spec(name)
        if spec is None:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        package = importlib.util.module_from_spec(spec)
        sys.modules[name] = package
        parent, _, child = name.rpartition(".")
        if parent:
            setattr(sys.modules[parent], child, package)  # as the import system binds a submodule
        packages.append(package)


def _run_on_first_use(package: ModuleType) -> None:
    """The package's ``__init__`` to be run when one of its attributes is first read."""
    importlib.util.LazyLoader(package.__spec__.loader).exec_module(package)
