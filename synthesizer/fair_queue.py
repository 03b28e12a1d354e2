"""A render worker's inbox: each session's messages in order, the sessions taken in turn.

Why not first come, first served: a worker serves many sessions, each with up to a window of
frames in flight (`session.SessionConfig.window`).  In arrival order a frame waits behind
every frame queued before it, so when one session sends a burst (three frames and a close at
once, a backlog after a network stall) or many start together, a steadily paced session waits
for all of them: its gap grows with the others' backlog.  Taken in turn, a session's next
message waits for at most one message of each other session with something queued, whatever
their backlogs; each session's own order (open, its frames, close) is kept, and so are the
answers' (`worker`).  A ``("stop",)`` is handed out once everything queued before it is.

Sans-IO apart from its lock: `put` from the thread that reads the pipe, `get` from the one
that renders.
"""

from __future__ import annotations

import threading
from collections import deque

STOP = ("stop",)


class SessionQueue:
    def __init__(self) -> None:
        self._pending: dict[str, deque] = {}  # session id -> its messages not yet handed out
        self._turns: deque[str] = deque()  # sessions with something pending, next first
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
                    self._turns.append(sid)
                queued.append(message)
            self._ready.notify()

    def end(self) -> None:
        """The input ended (the server is gone): what is queued is still handed out, then None."""
        with self._ready:
            self._ended = True
            self._ready.notify()

    def get(self) -> tuple | None:
        """The next message, waiting for one: the next session's oldest message, then ``("stop",)``
        once nothing is queued, then None once the input ended."""
        with self._ready:
            while not self._turns and not self._stopped and not self._ended:
                self._ready.wait()
            if self._turns:
                sid = self._turns.popleft()
                queued = self._pending[sid]
                message = queued.popleft()
                if queued:
                    self._turns.append(sid)
                else:
                    del self._pending[sid]
                return message
            return STOP if self._stopped else None
