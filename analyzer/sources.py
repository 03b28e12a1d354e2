"""Frame sources: a V4L2 camera, a video file, one image, or a folder of images.

A source yields `Frame`s: BGR uint8 images (OpenCV's layout) with an index, a media
timestamp and the monotonic time the frame was captured.  `open_source(spec)` picks the
kind from the spec.  Every open checks that a first frame can actually be decoded, so a
text file named .mp4 fails at open with a `SourceError`, not later.

Files run as fast as the consumer takes them; ``realtime=True`` paces a file at its frame
rate and then behaves like a live source.  The threads that hand frames over (decode ahead
for files, newest frame only for live sources) are in `analyzer.capture`.
"""

from __future__ import annotations

import logging
import os
import re
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from analyzer.errors import SourceError

log = logging.getLogger(__name__)

IMAGE_EXTENSIONS = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff", ".ppm", ".pgm"})

# Stills over this many pixels are refused from their header, before any decoding: decoded,
# a 30000x30000 PNG alone takes 2.7 GB (and, handed on, crashed the landmarker).  100 Mpx is
# above any camera's usual output; the tracker downscales what it is given beyond 4K anyway.
MAX_IMAGE_PIXELS = 100_000_000


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    image: (H, W, 3) uint8 BGR.
    index: 0-based position in the source (counts frames the source produced, dropped ones included).
    timestamp_s: media time (file: index / fps; live: seconds since the source opened).
    captured: time.perf_counter() when the frame left the decoder (latency is measured from it).
    name: file name for image sources, else "".
    decode_ms: time spent decoding this frame (the "decode" stage).
    dropped_before: frames the newest-frame capture threw away since the previous frame it
      handed on (always 0 for files read as fast as possible).
    prepared: the landmarker's input made from ``image`` in the decode thread
      (`analyzer.tracker.TrackerInput`), or None (the tracker makes it).
    """

    image: np.ndarray
    index: int
    timestamp_s: float
    captured: float
    name: str = ""
    decode_ms: float = 0.0
    dropped_before: int = 0
    prepared: object = None


class Source:
    """Base of the frame sources. Iterate it for frames; close it when done (or use `with`)."""

    live = False
    still = False  # each frame is an unrelated picture (single image, folder)

    def __init__(self, name: str, fps: float, size: tuple[int, int], frame_count: int | None):
        self.name = name
        self.fps = fps
        self.size = size  # (width, height) of the first frame
        self.frame_count = frame_count  # None when unknown (live)

    def frames(self) -> Iterator[Frame]:
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def quiet_native_video_logs() -> None:
    """Keep OpenCV's and its FFmpeg's own messages ("moov atom not found", "[ WARN:0@0.2] ...")
    off stderr, where a bad file is already reported in one line of ours.

    FFmpeg's level is read from the environment when a capture opens (a variable the user
    set wins); OpenCV's own is set through its API, as its variable is read only once.  The
    CLI calls this unless logging is at DEBUG.
    """
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET
    if "OPENCV_LOG_LEVEL" not in os.environ:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def _too_large(path: Path, size: tuple[int, int] | None) -> SourceError:
    shown = "" if size is None else f"{size[0]}x{size[1]}, "
    return SourceError(f"{path}: image too large ({shown}over {MAX_IMAGE_PIXELS // 1_000_000} megapixels); "
                       "refused before decoding, downscale it first")


def read_image(path: Path) -> np.ndarray:
    """BGR uint8 image, or a SourceError naming the file (missing, undecodable, too large).

    Stills are decoded by Pillow, not OpenCV: OpenCV's libpng and libjpeg print their own
    complaints about a damaged file straight to stderr, beside our one-line error.  Both
    wheels decode with the same libraries (the same pixels on tcce_dev, CK+ and Yale); EXIF
    orientation is applied as OpenCV's IMREAD_COLOR does.  A still over `MAX_IMAGE_PIXELS` is
    refused from its header (``Image.open`` reads no pixel data), before anything is decoded;
    that is the size check, so Pillow's own decompression-bomb warning (from 89 Mpx) is kept
    off stderr.
    """
    from PIL import Image, ImageOps

    if not path.is_file():
        raise SourceError(f"{path}: no such image file")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            im = Image.open(path)
        except Image.DecompressionBombError:  # over Pillow's own limit, itself above ours
            raise _too_large(path, None) from None
        except (OSError, ValueError, SyntaxError) as exc:  # not a format Pillow knows, or a broken header
            raise SourceError(f"{path}: not an image that can be decoded ({exc})") from None
        with im:
            if im.size[0] * im.size[1] > MAX_IMAGE_PIXELS:
                raise _too_large(path, im.size)
            try:
                return _bgr(ImageOps.exif_transpose(im))
            except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
                raise SourceError(f"{path}: not an image that can be decoded ({exc})") from None


def _bgr(im) -> np.ndarray:
    """(h, w, 3) uint8 BGR from any Pillow mode; 16-bit greys keep their top byte, as OpenCV does."""
    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        grey = (np.asarray(im, dtype=np.uint32) >> 8).clip(0, 255).astype(np.uint8)
        return np.repeat(grey[:, :, None], 3, axis=2)
    return np.ascontiguousarray(np.asarray(im.convert("RGB"))[:, :, ::-1])


def read_video_frames(path: str | Path) -> list[np.ndarray]:
    """Every frame of a video file in order, BGR uint8 (empty if OpenCV cannot read it)."""
    cap = cv2.VideoCapture(str(path))
    frames = []
    try:
        while True:
            ok, image = cap.read()
            if not ok:
                return frames
            frames.append(image)
    finally:
        cap.release()


class ImageSource(Source):
    """One still image, or a folder of images taken in name order (natural sort: 2 before 10)."""

    still = True

    def __init__(self, path: str | Path, fps: float = 30.0):
        path = Path(path)
        if path.is_dir():
            self.paths = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS),
                                key=lambda p: _natural_key(p.name))
            if not self.paths:
                raise SourceError(f"{path}: folder holds no images ({', '.join(sorted(IMAGE_EXTENSIONS))})")
        else:
            self.paths = [path]
        # The first image that decodes, kept for the first pass of `frames` (decoded once).
        self._first = self._first_readable(path)
        image = self._first[1]
        super().__init__(str(path), fps, (image.shape[1], image.shape[0]), len(self.paths))

    def _first_readable(self, path: Path) -> tuple[int, np.ndarray, float]:
        """(index, image, decode ms) of the first image that decodes: a folder is refused only when none does."""
        errors = []
        for i, p in enumerate(self.paths):
            t0 = time.perf_counter()
            try:
                return i, read_image(p), (time.perf_counter() - t0) * 1000.0
            except SourceError as exc:
                if len(self.paths) == 1:
                    raise
                errors.append(exc)
        raise SourceError(f"{path}: none of its {len(errors)} images can be read (first: {errors[0]})")

    def frames(self) -> Iterator[Frame]:
        first, self._first = self._first, None
        for i, p in enumerate(self.paths):
            if first is not None and i == first[0]:
                _, image, spent = first
            else:
                t0 = time.perf_counter()
                try:
                    image = read_image(p)
                except SourceError as exc:  # one bad picture in a folder is skipped, not fatal
                    log.warning("%s", exc)
                    continue
                spent = (time.perf_counter() - t0) * 1000.0
            yield Frame(image, i, i / self.fps, time.perf_counter(), p.name, spent)


# Pixels a frame up to which FFmpeg decodes a file on one thread (1080p).  The pipeline already
# decodes on a thread of its own beside the landmarker, and one decoding thread keeps ahead of
# it there: a 1080p H.264 frame 5.7-6.0 ms, 720p 1.6-1.7 ms, against the landmarker's 9-12.
# FFmpeg's own two frame threads cost 0.4-0.6 CPU-ms more a frame (measured here, decoding
# alone) on the two cores MediaPipe's graph also needs.  Larger frames keep FFmpeg's threads.
ONE_DECODING_THREAD_UP_TO = 1920 * 1080


def _open_video(path: Path) -> cv2.VideoCapture:
    """The file opened for decoding: on one FFmpeg thread up to `ONE_DECODING_THREAD_UP_TO` pixels."""
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if cap.isOpened() and 0 < cap.get(cv2.CAP_PROP_FRAME_WIDTH) * cap.get(cv2.CAP_PROP_FRAME_HEIGHT) \
            <= ONE_DECODING_THREAD_UP_TO:
        cap.release()  # the thread count is set as the decoder opens
        cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
    return cap


class VideoFileSource(Source):
    """A video file anything OpenCV's FFmpeg backend reads."""

    def __init__(self, path: str | Path, realtime: bool = False, fps: float | None = None):
        path = Path(path)
        if not path.exists():
            raise SourceError(f"{path}: no such file")
        if not path.is_file():
            raise SourceError(f"{path}: not a regular file")
        cap = _open_video(path)
        t0 = time.perf_counter()
        ok, first = cap.read() if cap.isOpened() else (False, None)
        self._first_ms = (time.perf_counter() - t0) * 1000.0
        if not ok or first is None:
            cap.release()
            raise SourceError(f"{path}: no video stream OpenCV/FFmpeg can decode")
        self._cap = cap
        self._first = first
        native = cap.get(cv2.CAP_PROP_FPS)
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        super().__init__(str(path), fps or (native if 1.0 <= native <= 1000.0 else 30.0),
                         (first.shape[1], first.shape[0]), count if count > 0 else None)
        self.realtime = realtime
        self.live = realtime

    def _decode(self) -> Iterator[Frame]:
        frame, index, spent = self._first, 0, self._first_ms
        self._first = None
        while frame is not None:
            yield Frame(frame, index, index / self.fps, time.perf_counter(), decode_ms=spent)
            t0 = time.perf_counter()
            ok, frame = self._cap.read()
            spent = (time.perf_counter() - t0) * 1000.0
            if not ok:
                break
            index += 1

    def frames(self) -> Iterator[Frame]:
        if not self.realtime:
            return self._decode()
        return _paced(self._decode(), self.fps)

    def close(self) -> None:
        self._cap.release()


def _paced(frames: Iterator[Frame], fps: float) -> Iterator[Frame]:
    """Release each frame at its media time, as a camera would."""
    start = time.perf_counter()
    for f in frames:
        wait = start + f.index / fps - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        yield Frame(f.image, f.index, f.timestamp_s, time.perf_counter(), f.name, f.decode_ms)


class CameraSource(Source):
    """A V4L2 camera: ``/dev/videoN`` or an index N, with a requested size and rate."""

    live = True

    def __init__(self, device: str | int, width: int | None = None, height: int | None = None,
                 fps: float | None = None):
        if isinstance(device, str) and not os.path.exists(device):
            raise SourceError(f"{device}: no such camera device")
        target = device if isinstance(device, int) else str(device)
        cap = cv2.VideoCapture(target, cv2.CAP_V4L2)
        if not cap.isOpened():
            cap.release()
            raise SourceError(f"{device}: cannot open camera (missing device, busy, or no permission)")
        if width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        if height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        if fps:
            cap.set(cv2.CAP_PROP_FPS, fps)
        ok, first = cap.read()
        if not ok or first is None:
            cap.release()
            raise SourceError(f"{device}: camera opened but gave no frame")
        self._cap = cap
        native = cap.get(cv2.CAP_PROP_FPS)
        super().__init__(str(device), fps or (native if native > 0 else 30.0), (first.shape[1], first.shape[0]), None)

    def frames(self) -> Iterator[Frame]:
        start = time.perf_counter()
        index = 0
        while True:
            t0 = time.perf_counter()
            ok, image = self._cap.read()
            if not ok:
                raise SourceError(f"{self.name}: camera stopped delivering frames")
            now = time.perf_counter()
            yield Frame(image, index, now - start, now, decode_ms=(now - t0) * 1000.0)
            index += 1

    def close(self) -> None:
        self._cap.release()


def open_source(spec: str | int, *, realtime: bool = False, fps: float | None = None,
                width: int | None = None, height: int | None = None) -> Source:
    """A source from a spec: int or digits or /dev/videoN -> camera; image or folder -> stills; else video."""
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        return CameraSource(int(spec), width, height, fps)
    if spec.startswith("/dev/video"):
        return CameraSource(spec, width, height, fps)
    path = Path(spec)
    if path.is_dir() or path.suffix.lower() in IMAGE_EXTENSIONS:
        return ImageSource(path, fps or 30.0)
    return VideoFileSource(path, realtime=realtime, fps=fps)
