"""Face and feature tracking: MediaPipe Tasks FaceLandmarker, one face, 478 landmarks (iris included).

VIDEO running mode for frame sequences (the landmarker tracks between frames; timestamps
must increase, which `FaceTracker.track` enforces), IMAGE mode for unrelated stills (a still
where no face is found is read again inside a border: `analyzer.tight_crops`).
"No face" is said explicitly: `track` returns None, never an empty array.

The blendshapes and the facial transformation matrix are kept on each `Detection` when asked
for; the analyzer's pipeline asks for neither (`analyzer.pipeline.video_tracker`), the matrix
is only a reference to evaluate our own pose (`lab.evaluate_pose`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from analyzer.landmarker_import import landmarker_api
from analyzer.landmarker_output import CResultReader, LandmarkerOutput, from_result
from analyzer.tight_crops import with_border, without_border

log = logging.getLogger(__name__)

# Frames over this many pixels are downscaled before the landmarker (which needs nothing near
# it: it works on 128x128 and 256x256 crops, and crashed on a frame over 2**31 bytes).  4K UHD
# passes untouched; the landmarks are reported in the original frame's pixels either way.
MAX_TRACK_PIXELS = 3840 * 2160


# The landmarker's 52 blendshape scores, in the order its model gives them (its category names;
# `tests/analyzer` checks them against the landmarker's own).
BLENDSHAPE_NAMES: tuple[str, ...] = (
    "_neutral", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight", "eyeLookDownLeft",
    "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft", "eyeLookOutRight",
    "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight",
    "jawForward", "jawLeft", "jawOpen", "jawRight", "mouthClose", "mouthDimpleLeft", "mouthDimpleRight",
    "mouthFrownLeft", "mouthFrownRight", "mouthFunnel", "mouthLeft", "mouthLowerDownLeft",
    "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight", "mouthPucker", "mouthRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft",
    "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    "noseSneerLeft", "noseSneerRight",
)


@dataclass(frozen=True)
class Detection:
    """One tracked face.

    normalized: (478, 3) float64, MediaPipe's x, y in [0, 1] of the image and z (scaled like x).
    pixels: (478, 3) float64, x*W, y*H, z*W (pixels; v down).
    size: (W, H) of the image.
    blendshapes: (52,) float32 scores in `mediapipe`'s Blendshapes order, or None if not asked for.
    transform: (4, 4) the landmarker's facial transformation matrix (canonical -> camera), or None.
    """

    normalized: np.ndarray
    pixels: np.ndarray
    size: tuple[int, int]
    blendshapes: np.ndarray | None
    transform: np.ndarray | None

    def in_frame(self, margin: float = 0.0) -> np.ndarray:
        """(478,) bool: landmarks inside the image (landmarks outside are guesses)."""
        xy = self.normalized[:, :2]
        return np.all((xy >= -margin) & (xy <= 1.0 + margin), axis=1)

    def named_blendshapes(self) -> dict[str, float]:
        """{`BLENDSHAPE_NAMES` name: score}, empty if the landmarker was not asked for them."""
        return {} if self.blendshapes is None else dict(zip(BLENDSHAPE_NAMES, map(float, self.blendshapes)))


def _within_track_size(bgr: np.ndarray) -> np.ndarray:
    """The image, downscaled (area-averaged) to at most `MAX_TRACK_PIXELS` when over it."""
    h, w = bgr.shape[:2]
    if w * h <= MAX_TRACK_PIXELS:
        return bgr
    scale = (MAX_TRACK_PIXELS / (w * h)) ** 0.5
    return cv2.resize(bgr, (max(1, int(w * scale)), max(1, int(h * scale))), interpolation=cv2.INTER_AREA)


@contextlib.contextmanager
def _native_stderr_silenced(enabled: bool):
    """Send the C++ side's start-up chatter (absl/TFLite lines on fd 2) to /dev/null.

    MediaPipe's native code logs before Python can configure it (GLOG_minloglevel is not
    honoured by this build), so the only way to keep the CLI's stderr to our own one-line
    messages is to point fd 2 elsewhere while the landmarker starts.  Python exceptions
    are unaffected (they are raised after fd 2 is restored).
    """
    if not enabled:
        yield
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


@dataclass(frozen=True)
class TrackerInput:
    """A frame made ready for the landmarker (`FaceTracker.prepare`), in whatever thread decoded it.

    image: the mediapipe.Image (SRGB, at most `MAX_TRACK_PIXELS`).
    size: (W, H) of the original frame, in whose pixels the landmarks are reported.
    still: the BGR picture `image` was made from, kept for a still (IMAGE mode) to be read
    again inside a border when no face is found (`analyzer.tight_crops`); None in video.
    """

    image: object
    size: tuple[int, int]
    still: np.ndarray | None = None


class FaceTracker:
    """A FaceLandmarker owned for a session; close it explicitly (or use `with`).

    ``track(bgr)`` is ``detect(prepare(bgr))``, and ``detect`` is ``detection(landmark(...))``:
    `prepare` (colour conversion, downscaling of huge frames) and `detection` (the result as
    arrays) need no landmarker, so they may run in other threads than the landmarker's.
    ``landmarker`` is MediaPipe's own object; `landmark` reads its result through
    `analyzer.landmarker_output` (the public result is the fallback and the tests' reference).
    """

    def __init__(self, *, video: bool = True, model_path: str | Path | None = None,
                 blendshapes: bool = True, transform: bool = True,
                 min_detection_confidence: float = 0.5, min_presence_confidence: float = 0.5,
                 min_tracking_confidence: float = 0.5):
        # Quieten the C++ side's start-up chatter unless the user asked for it.
        os.environ.setdefault("GLOG_minloglevel", "2")
        mp = landmarker_api()
        if model_path is None:
            from protocol.asset_dir import asset_path

            model_path = asset_path("face_landmarker.task")
        self._mp_image = mp.Image
        self._srgb = mp.ImageFormat.SRGB
        options = mp.FaceLandmarkerOptions(
            base_options=mp.BaseOptions(model_asset_path=str(model_path)),
            running_mode=mp.RunningMode.VIDEO if video else mp.RunningMode.IMAGE,
            num_faces=1,
            min_face_detection_confidence=min_detection_confidence,
            min_face_presence_confidence=min_presence_confidence,
            min_tracking_confidence=min_tracking_confidence,
            output_face_blendshapes=blendshapes,
            output_facial_transformation_matrixes=transform,
        )
        self.video = video
        # Quiet unless the analyzer logs at DEBUG: the native lines say nothing a user acts on.
        self._silence = not logging.getLogger("analyzer").isEnabledFor(logging.DEBUG)
        with _native_stderr_silenced(self._silence):
            self.landmarker = mp.FaceLandmarker.create_from_options(options)
        self._reader = CResultReader.of(self.landmarker, video)
        self._last_ms = -1
        self._first = True
        self._closed = False

    def prepare(self, bgr: np.ndarray) -> TrackerInput:
        """A BGR uint8 image as the landmarker takes it (RGB, within `MAX_TRACK_PIXELS`)."""
        h, w = bgr.shape[:2]
        within = _within_track_size(bgr)
        return TrackerInput(self._image(within), (w, h), None if self.video else within)

    def _image(self, bgr: np.ndarray):
        return self._mp_image(image_format=self._srgb, data=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))

    def track(self, bgr: np.ndarray, timestamp_s: float = 0.0) -> Detection | None:
        """Landmarks of the face in a BGR uint8 image, or None when there is no face."""
        return self.detect(self.prepare(bgr), timestamp_s)

    def detect(self, prepared: TrackerInput, timestamp_s: float = 0.0) -> Detection | None:
        """Landmarks of the face in a prepared frame, or None when there is no face."""
        return self.detection(self.landmark(prepared, timestamp_s), prepared.size)

    def landmark(self, prepared: TrackerInput, timestamp_s: float = 0.0) -> LandmarkerOutput | None:
        """The landmarker's output for a prepared frame as arrays (`detection` makes the
        `Detection`), None when it found no face (a still: not even inside a border)."""
        if self._closed:
            raise RuntimeError("the face tracker is closed")
        ms = 0
        if self.video:
            ms = max(int(round(timestamp_s * 1000.0)), self._last_ms + 1)  # strictly increasing
            self._last_ms = ms
        output = self._read(prepared.image, ms)
        if output is None and prepared.still is not None:
            bordered, border = with_border(prepared.still)
            found = self._read(self._image(bordered), ms)
            if found is not None:
                h, w = prepared.still.shape[:2]
                output = without_border(found, (w, h), border)
        return output

    def _read(self, image, ms: int) -> LandmarkerOutput | None:
        # The first inference prints one more native line; silence that one too.
        with _native_stderr_silenced(self._first and self._silence):
            if self._reader is not None:
                output = self._reader(image, ms)
            elif self.video:
                output = from_result(self.landmarker.detect_for_video(image, ms))
            else:
                output = from_result(self.landmarker.detect(image))
        self._first = False
        return output

    @staticmethod
    def detection(output: LandmarkerOutput | None, size: tuple[int, int]) -> Detection | None:
        """A `Detection` from the landmarker's output for a (W, H) frame, or None when it found no face."""
        if output is None:
            return None
        w, h = size
        px = output.normalized * np.array([w, h, w], dtype=np.float64)
        return Detection(output.normalized, px, (w, h), output.blendshapes, output.transform)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            # With the reader, no call may be inside the landmarker while it is freed.
            with self._reader.lock if self._reader is not None else contextlib.nullcontext():
                self.landmarker.close()

    def __enter__(self) -> "FaceTracker":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
