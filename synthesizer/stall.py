"""Is a peer delivering far below the frame rate its header declared?  (`StallMeter`)

A client that drips one frame every few seconds never trips the idle timeout, yet holds a
session slot for ever.  A session whose peer delivered fewer than ``fraction`` of its
declared frames over the last ``window`` seconds is stalled.  Time the server itself
spent not reading (backpressure: the renderer was behind) is not counted against the
peer.  A header rate so low that the window expects fewer than `MIN_EXPECTED` frames is
left to the idle timeout.

The meter runs from the peer's first frame, not from Accept: a sender may take a while to
start (a live analyzer whose landmarker is still loading on a busy machine).  But no later
than `START_GRACE` after Accept: else a client that waits just under the idle timeout before
each frame would hold its slot for the idle timeout plus a window, not the window alone.
"""

from __future__ import annotations

import time
from collections import deque

STALL_WINDOW = 5.0  # s of the peer's time judged at once
STALL_FRACTION = 0.1  # of the declared rate: a camera at half its rate is slow, not stalled
MIN_EXPECTED = 2.0  # frames: below this per window the rate says nothing
START_GRACE = 5.0  # s after Accept that a sender may take to send its first frame


class StallMeter:
    def __init__(self, fps: float, window: float = STALL_WINDOW, fraction: float = STALL_FRACTION,
                 clock=time.monotonic, start_grace: float = START_GRACE):
        self.window, self.clock = window, clock
        self.needed = fps * window * fraction
        self.enabled = window > 0 and self.needed >= MIN_EXPECTED
        self._paused = 0.0  # total seconds not reading, by our own choice
        self._start: float | None = None  # peer time of the first frame
        self._latest_start = self._peer_time() + start_grace  # the meter runs from here if no frame came yet
        self._frames = 0
        self._samples: deque[tuple[float, int]] = deque()  # (peer time, frames so far)

    def _peer_time(self) -> float:
        return self.clock() - self._paused

    def received(self, frames: int = 1) -> None:
        self._frames += frames
        now = self._peer_time()
        if self._start is None:
            self._start = now
        self._samples.append((now, self._frames))
        while len(self._samples) > 2 and self._samples[1][0] <= now - self.window:
            self._samples.popleft()  # keep one sample at or before the window's start

    def paused(self, seconds: float) -> None:
        """The server did not read for ``seconds`` (backpressure): not the peer's time."""
        self._paused += max(0.0, seconds)

    def stalled(self) -> bool:
        if not self.enabled:
            return False
        now = self._peer_time()
        start = self._latest_start if self._start is None else min(self._start, self._latest_start)
        if now - start < self.window:
            return False  # not judged before one whole window has passed since the meter started
        since = now - self.window
        before = 0
        for t, n in self._samples:
            if t > since:
                break
            before = n
        return self._frames - before < self.needed

    def describe(self, fps: float) -> str:
        return (f"fewer than {self.needed:.0f} frames in {self.window:g} s "
                f"({100 * self.needed / (fps * self.window):.0f}% of the declared {fps:g} fps)")
