"""The landmarker's result as arrays: read from its C struct in one copy, or from the public result.

Why not MediaPipe's own result object: its Python wrapper turns every call's C struct into 478
`NormalizedLandmark` objects (and 52 `Category` objects with blendshapes), one attribute at a time
under the interpreter lock - 0.35 ms a frame on a call of about 5 - and the analyzer then turns
those objects back into one array.  In a sequence the landmarker's thread shares the lock with
the decoding and measuring threads (`analyzer.pipeline`), so each such millisecond is one the
landmarker's thread may also wait for (issue 13).  `CResultReader` makes the same C call as
`FaceLandmarker.detect_for_video` / `detect` through the same ctypes functions (so errors are
raised as MediaPipe raises them) and copies the floats straight out of the struct with numpy.

It also makes the call from the caller's thread.  MediaPipe's wrapper hands every landmarker call
to a one-thread executor (its `SerialDispatcher`, which serialises calls into the C library) and
waits for it: two thread hand-overs a frame, each one waiting for the interpreter lock and for a
core - 0.01-0.16 ms a call with the landmarker alone (`python -m lab.bench.landmarker`), more
inside the analyzer, where decoding and measuring threads hold both (`python -m lab.bench.analyzer`).  The reader calls the same
ctypes function directly, serialised by a lock of its own (`lock`, which closing takes too), as
MediaPipe's own `Image` calls the library directly from any thread.

It uses the wrapper's ctypes layer, which is not MediaPipe's public API: `CResultReader.of`
returns None when that layer is not as this module expects (another mediapipe than the pinned
one), and the tracker then reads the public result with `from_result` - the same arrays (tested).
"""

from __future__ import annotations

import ctypes
import importlib
import logging
import threading
from typing import NamedTuple

import numpy as np

from analyzer.landmarker_import import MODULES

log = logging.getLogger(__name__)

# The wrapper's ctypes layer this reads (mediapipe 1.2.3's layout), besides the landmarker's own module.
_C_LAYER = tuple(f"mediapipe.tasks.python.{name}" for name in (
    "components.containers.category_c", "components.containers.landmark_c", "core.mediapipe_c_utils"))


class LandmarkerOutput(NamedTuple):
    """One face as the landmarker gave it.

    normalized: (478, 3) float64, x, y in [0, 1] of the image and z scaled like x.
    blendshapes: (52,) float32 scores in the model's order, or None if not asked for.
    transform: (4, 4) float64 facial transformation matrix, or None if not asked for.
    """

    normalized: np.ndarray
    blendshapes: np.ndarray | None
    transform: np.ndarray | None


def from_result(result) -> LandmarkerOutput | None:
    """The first face of MediaPipe's public `FaceLandmarkerResult`, None when it found none."""
    if not result.face_landmarks or not result.face_landmarks[0]:
        return None
    norm = np.array([(p.x, p.y, p.z) for p in result.face_landmarks[0]], dtype=np.float64)
    shapes = None
    if result.face_blendshapes:
        shapes = np.array([c.score for c in result.face_blendshapes[0]], dtype=np.float32)
    matrix = None
    if result.facial_transformation_matrixes:
        matrix = np.asarray(result.facial_transformation_matrixes[0], dtype=np.float64).reshape(4, 4)
    return LandmarkerOutput(norm, shapes, matrix)


def _float_fields(struct: type, names: tuple[str, ...]) -> np.dtype:
    """A numpy dtype viewing the float32 fields `names` of a ctypes struct, at its offsets and size."""
    return np.dtype({"names": list(names), "formats": ["<f4"] * len(names),
                     "offsets": [getattr(struct, n).offset for n in names], "itemsize": ctypes.sizeof(struct)})


def _records(pointer, count: int, dtype: np.dtype) -> np.ndarray:
    """`count` structs at `pointer`, copied (the C result is freed right after)."""
    return np.frombuffer(ctypes.string_at(pointer, count * dtype.itemsize), dtype=dtype)


class CResultReader:
    """Calls one landmarker and reads its result struct into a `LandmarkerOutput`."""

    def __init__(self, landmarker, video: bool, result_type: type, landmark_dtype: np.dtype,
                 category_dtype: np.dtype, check_status):
        lib = landmarker._lib._lib  # the ctypes library behind MediaPipe's SerialDispatcher
        self._landmarker = landmarker  # its handle is read at each call: close() frees and clears it
        self._detect = lib.MpFaceLandmarkerDetectForVideo if video else lib.MpFaceLandmarkerDetectImage
        self._close = lib.MpFaceLandmarkerCloseResult
        self._error_free = lib.MpErrorFree
        self._check_status = check_status
        self._video = video
        # One call at a time into this landmarker, and none while it is being closed.
        self.lock = threading.Lock()
        self._result_type = result_type
        self._landmark = landmark_dtype
        self._category = category_dtype

    @classmethod
    def of(cls, landmarker, video: bool) -> CResultReader | None:
        """A reader for `landmarker`, or None when mediapipe's ctypes layer is not the expected one."""
        try:
            # By full name, touching no package: `analyzer.landmarker_import` imported them without
            # running mediapipe's package __init__ modules, and reading a package's attribute would.
            category_c, landmark_c, c_utils = (importlib.import_module(name) for name in _C_LAYER)
            face_landmarker = importlib.import_module(MODULES["face_landmarker"])
            handle_status = c_utils.handle_status
            result_type = face_landmarker.MpFaceLandmarkerResultC
            landmarker._handle  # noqa: B018 - read at each call; absent in another wrapper
            lib = landmarker._lib._lib
            for name in ("MpFaceLandmarkerDetectForVideo", "MpFaceLandmarkerDetectImage"):
                if getattr(lib, name).argtypes is None:  # typed by the wrapper when it was made
                    raise AttributeError(f"{name} has no signature")
            fields = {name for name, _ in result_type._fields_}
            if not {"face_landmarks", "face_landmarks_count", "face_blendshapes", "face_blendshapes_count",
                    "facial_transformation_matrixes", "facial_transformation_matrixes_count"} <= fields:
                raise AttributeError("MpFaceLandmarkerResultC has other fields")
            return cls(landmarker, video, result_type,
                       _float_fields(landmark_c.MpNormalizedLandmarkC, ("x", "y", "z")),
                       _float_fields(category_c.MpCategoryC, ("score",)), handle_status)
        except (ImportError, AttributeError) as exc:
            log.debug("reading the landmarker's public result (%s)", exc)
            return None

    def __call__(self, image, timestamp_ms: int = 0) -> LandmarkerOutput | None:
        """Landmark a mediapipe.Image (`timestamp_ms` in VIDEO mode); None when there is no face."""
        with self.lock:
            handle = self._landmarker._handle
            if not handle:
                raise RuntimeError("the landmarker is closed")
            result = self._result_type()
            time_args = (timestamp_ms,) if self._video else ()
            error = ctypes.c_char_p()
            status = self._detect(handle, image._image_ptr, None, *time_args, ctypes.byref(result),
                                  ctypes.byref(error))
            try:
                self._check_status(status, error)  # raises as MediaPipe's wrapper does
            finally:
                if error.value is not None:
                    self._error_free(error)
            try:
                return self._read(result)
            finally:
                self._close(ctypes.byref(result))

    def _read(self, result) -> LandmarkerOutput | None:
        if not result.face_landmarks_count:
            return None
        face = result.face_landmarks[0]
        if not face.landmarks_count:
            return None
        points = _records(face.landmarks, face.landmarks_count, self._landmark)
        norm = np.stack([points["x"], points["y"], points["z"]], axis=1).astype(np.float64)
        shapes = None
        if result.face_blendshapes_count:
            cats = result.face_blendshapes[0]
            shapes = _records(cats.categories, cats.categories_count, self._category)["score"].astype(np.float32)
        matrix = None
        if result.facial_transformation_matrixes_count:
            matrix = np.asarray(result.facial_transformation_matrixes[0].to_numpy(), dtype=np.float64).reshape(4, 4)
        return LandmarkerOutput(norm, shapes, matrix)
