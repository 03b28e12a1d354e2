"""The threads that hand a source's frames to the pipeline, decoding while it tracks.

* Live sources (cameras) run in real time and never queue: `LatestFrameGrabber` reads in
  its own thread and keeps only the newest frame (MediaPipe's flow-limiter idea), so a slow
  consumer drops frames instead of falling behind.  Each frame handed on carries the count
  of frames dropped before it (`Frame.dropped_before`).
* Files run as fast as the consumer takes them: `Prefetcher` decodes ahead in a thread
  (bounded, lossless) so decoding overlaps tracking; it also makes each frame's landmarker
  input there (``prepare``), off the landmarker's thread.

`threaded_frames(source)` picks the right one.  `Prefetcher` runs any iterator ahead in a
thread of its own: the pipeline also runs the landmarker that way (`analyzer.pipeline`).
`opencv_on_one_thread()` keeps OpenCV's own thread pool out of it (the daemon calls it).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace

import cv2
import numpy as np

from analyzer.sources import Frame, Source

_END = object()


def opencv_on_one_thread() -> None:
    """OpenCV's own thread pool off for this process (decoding keeps FFmpeg's threads).

    Why: the analyzer's only OpenCV work per frame is the colour conversion for the landmarker,
    in the decode thread, 0.15 ms at 640x480 on one thread and no faster on two; split over the
    pool, whose workers then spin waiting for more, it cost 1.0-1.9 CPU-ms a frame (measured
    here: threads named "python" in `lab.bench.analyzer`'s CPU accounting) on the two cores
    MediaPipe's graph also needs.  Process-wide, so called once, before the threads start."""
    cv2.setNumThreads(1)


class _Worker:
    """A daemon thread that iterates a source's frames and hands them over; errors travel too."""

    def __init__(self, frames: Iterator, name: str):
        self._frames = frames
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def _run(self) -> None:
        try:
            for frame in self._frames:
                if self._stop.is_set():
                    break
                self.put(frame)
        except BaseException as exc:  # handed to the consumer, re-raised there
            self.error = exc
        finally:
            self.put(_END)

    def put(self, item) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        self._stop.set()

    def close(self, timeout_s: float = 2.0) -> bool:
        """Stop the thread and wait for it; True once it has ended."""
        self.stop()
        self._thread.join(timeout=timeout_s)
        return not self._thread.is_alive()


class Prefetcher(_Worker):
    """Run an iterator ahead in a thread (decoding, by default), lossless, at most `depth` items buffered."""

    def __init__(self, items: Iterator, depth: int = 4, name: str = "decode"):
        super().__init__(items, name)
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._thread.start()

    def put(self, item) -> None:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def __iter__(self) -> Iterator:
        while True:
            item = self._q.get()
            if item is _END:
                if self.error is not None:
                    raise self.error
                return
            yield item


class LatestFrameGrabber(_Worker):
    """Read a live source in a thread and keep only the newest frame (drop, never queue).

    Each frame handed on says how many were dropped before it (`Frame.dropped_before`), so
    the count travels forward with the frames; `dropped` is this grabber's running total.
    """

    def __init__(self, frames: Iterator[Frame]):
        super().__init__(frames, "capture")
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._ended = False
        self._unreported = 0  # drops since the last frame handed on
        self.dropped = 0
        self._thread.start()

    def put(self, item) -> None:
        with self._cond:
            if item is _END:
                self._ended = True
            else:
                if self._latest is not None:
                    self.dropped += 1
                    self._unreported += 1
                self._latest = item
            self._cond.notify()

    def __iter__(self) -> Iterator[Frame]:
        while True:
            with self._cond:
                while self._latest is None and not self._ended:
                    self._cond.wait()
                item, self._latest = self._latest, None
                drops, self._unreported = self._unreported, 0
            if item is None:  # ended and nothing left
                if self.error is not None:
                    raise self.error
                return
            yield replace(item, dropped_before=item.dropped_before + drops) if drops else item


def threaded_frames(source: Source, depth: int = 4, prepare: Callable[[np.ndarray], object] | None = None):
    """The source's frames through the right thread: newest-only for live, prefetch for files.

    prepare: applied to each file frame's image in the decode thread (`Frame.prepared`; its
    time counts as decoding).  Live frames are not prepared there: most may be dropped.
    """
    if source.live:
        return LatestFrameGrabber(source.frames())
    frames = source.frames() if prepare is None else _prepared(source.frames(), prepare)
    return Prefetcher(frames, depth)


def _prepared(frames: Iterator[Frame], prepare: Callable[[np.ndarray], object]) -> Iterator[Frame]:
    for f in frames:
        t0 = time.perf_counter()
        made = prepare(f.image)
        yield replace(f, prepared=made, decode_ms=f.decode_ms + (time.perf_counter() - t0) * 1000.0)
