"""Refused connections in the log: at most one line per address and kind a second, with a count.

Why: one bad client's refusal, with its reason, is what an operator wants to read.  A flood
writes a line per connection.  Measured: 1,000 hostile connections in 1.4 s wrote 1,652 lines of
"more than 32 handshakes pending", 121 of "bad header" and 54 of "model mismatch".  The log then
grows as fast as anyone can connect (a disk filled from outside), and each line is a write on the
event loop that serves the live sessions.  So the first refusal of a kind from an address is
logged at once.  Those after it within ``interval`` seconds are counted, and the count goes with
the next line written for that address and kind, or with `flush` when the server closes.

Sans-IO apart from the logger it writes to and its clock.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

INTERVAL_S = 1.0  # s: one line per address and kind this often, at most
MAX_KEYS = 4096  # addresses and kinds remembered; beyond, those quiet for an interval are forgotten


class RefusalLog:
    def __init__(self, logger: logging.Logger, interval: float = INTERVAL_S, clock: Callable[[], float] = time.monotonic):
        self.logger, self.interval, self._clock = logger, interval, clock
        self._keys: dict[tuple, list] = {}  # (address, kind) -> [when its last line was written, lines held back]

    def log(self, level: int, key: tuple, message: str, *args) -> bool:
        """``logger.log(level, message, *args)`` unless a line of ``key`` was written less than
        ``interval`` ago (then it is counted); True if written.  ``key``: (address, kind of refusal)."""
        now = self._clock()
        state = self._keys.get(key)
        if state is not None and now - state[0] < self.interval:
            state[1] += 1
            return False
        held = state[1] if state is not None else 0
        if held:
            message += " (and %d more like it in the %.0f s before, not logged one by one)"
            args += (held, now - state[0])
        self.logger.log(level, message, *args)
        if state is None and len(self._keys) >= MAX_KEYS:
            self._forget_quiet(now)
        self._keys[key] = [now, 0]
        return True

    def flush(self) -> None:
        """One line for each address and kind with refusals still held back (the server is closing)."""
        for (address, _), (_, held) in self._keys.items():
            if held:
                self.logger.warning("%s: %d more refusals like the last one logged, not logged one by one",
                                    address, held)
        self._keys.clear()

    def _forget_quiet(self, now: float) -> None:
        for k in [k for k, (when, held) in self._keys.items() if now - when >= self.interval and not held]:
            del self._keys[k]
