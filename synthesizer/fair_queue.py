"""A render worker's inbox: each session's messages in order, the running sessions taken in
turn, a session's start in the worker's spare time.

Why not first come, first served: a worker serves many sessions, each with up to a window of
frames in flight (`session.SessionConfig.window`).  In arrival order a frame waits behind
every frame queued before it, so when one session sends a burst (three frames and a close at
once, a backlog after a network stall) or many start together, a steadily paced session waits
for all of them: its gap grows with the others' backlog.  Taken in turn, a session's next
message waits for at most one message of each other session with something queued, whatever
their backlogs; each session's own order (open, its frames, close) is kept, and so are the
answers' (`worker`).  A ``("stop",)`` is handed out once everything queued before it is.

Why a start waits: a session's first messages cost the most (its outputs open, and its video's
encoder starts with the first frame: about 6 ms at 160x120 against 3 for a later frame), and
when many sessions start at once a running session would wait for one start of each of them
in every round (a 15-session burst stalled a paced session for 50-90 ms against its 33 ms
pace).  So a session that has not had a frame handed out yet is *starting*: its messages go
when no running session has one queued, the longest-waiting start first.  A new caller's first
picture is a few milliseconds later, which nobody sees; a stall of the picture already moving
is what people notice.  A start is never starved: once its oldest message has waited
``patience`` seconds, the session takes its turn with the running ones.

Sans-IO apart from its lock and its clock: `put` from the thread that reads the pipe, `get`
from the one that renders.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

STOP = ("stop",)

# s: how long a starting session's message may wait for running sessions before it takes its
# turn with them: three frames at 30 fps, about what a caller's picture takes to appear anyway
START_PATIENCE_S = 0.1


class SessionQueue:
    def __init__(self, patience: float = START_PATIENCE_S, clock: Callable[[], float] = time.monotonic) -> None:
        self.patience, self._clock = patience, clock
        self._pending: dict[str, deque] = {}  # session id -> its (arrival time, message) not yet handed out
        self._turns: deque[str] = deque()  # running sessions with something pending, next first
        # starting sessions with something pending (not in _turns); a dict keeps the order they came in
        self._starting: dict[str, None] = {}
        self._running: set[str] = set()  # sessions that have had a frame handed out and not yet closed
        self._stopped = False
        self._ended = False
        self._ready = threading.Condition()

    def put(self, message: tuple) -> None:
        """A message from the server: ``(kind, sid, ...)``, or ``("stop",)``."""
        with self._ready:
            if message[0] == "stop":
                self._stopped = True
            else:
                sid = message[1]
                queued = self._pending.setdefault(sid, deque())
                if not queued:
                    self._queue_up(sid)
                queued.append((self._clock(), message))
            self._ready.notify()

    def end(self) -> None:
        """The input ended (the server is gone): what is queued is still handed out, then None."""
        with self._ready:
            self._ended = True
            self._ready.notify()

    def has_message(self) -> bool:
        """Whether `get` would return at once."""
        with self._ready:
            return bool(self._turns or self._starting or self._stopped or self._ended)

    def get(self) -> tuple | None:
        """The next message, waiting for one: the next running session's oldest message, else the
        longest-waiting start's; then ``("stop",)`` once nothing is queued, then None once the input ended."""
        with self._ready:
            while not self._turns and not self._starting and not self._stopped and not self._ended:
                self._ready.wait()
            self._admit_the_patient()
            if self._turns:
                return self._hand_out(self._turns.popleft())
            if self._starting:
                sid = min(self._starting, key=lambda s: self._pending[s][0][0])
                del self._starting[sid]
                return self._hand_out(sid)
            return STOP if self._stopped else None

    def _admit_the_patient(self) -> None:
        """Starting sessions whose oldest message has waited ``patience`` take turns with the running ones."""
        now = self._clock()
        for sid in sorted((s for s in self._starting if now - self._pending[s][0][0] >= self.patience),
                          key=lambda s: self._pending[s][0][0]):
            del self._starting[sid]
            self._turns.append(sid)

    def _queue_up(self, sid: str) -> None:
        """``sid`` (just given something pending) waits for its turn, or for the worker's spare time."""
        if sid in self._running:
            self._turns.append(sid)
        else:
            self._starting[sid] = None

    def _hand_out(self, sid: str) -> tuple:
        """``sid``'s oldest message; the session goes back among those with something pending."""
        queued = self._pending[sid]
        _, message = queued.popleft()
        if message[0] == "frame":
            self._running.add(sid)
        elif message[0] == "close":
            self._running.discard(sid)
        if queued:
            self._queue_up(sid)
        else:
            del self._pending[sid]
        return message
