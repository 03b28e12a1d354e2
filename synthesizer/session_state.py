"""A live session's states and how it ended: the one place that changes them (as h11's _state.py).

::

    HANDSHAKE --header checked--> OPENING --outputs open--> STREAMING --server stops--> DRAINING
        |                            |                          |                          |
        +--------> REFUSED <---------+                          +------> CLOSING <---------+
        (bad header, busy, outputs cannot be opened,                       |
         peer gone before Accept)                                          v
                                                                          DONE

A session that was never accepted ends REFUSED and leaves no outputs.  An accepted one
always passes through CLOSING (frames in flight finished, outputs closed) to DONE.  Its
`Ending` says why it ended; the first ending recorded wins (a shutdown that follows a
malformed frame does not hide the malformed frame).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class State(enum.Enum):
    HANDSHAKE = "handshake"  # reading the session header
    OPENING = "opening"  # the header is fine: opening the outputs before answering Accept
    STREAMING = "streaming"  # accepted: frames flow to the renderer
    DRAINING = "draining"  # the server is stopping: rendering what has already arrived
    CLOSING = "closing"  # ended: finishing the frames in flight, closing the outputs
    DONE = "done"  # outputs closed, the result is final
    REFUSED = "refused"  # never accepted


TRANSITIONS: dict[State, frozenset[State]] = {
    State.HANDSHAKE: frozenset({State.OPENING, State.REFUSED}),
    State.OPENING: frozenset({State.STREAMING, State.REFUSED}),
    State.STREAMING: frozenset({State.DRAINING, State.CLOSING}),
    State.DRAINING: frozenset({State.CLOSING}),
    State.CLOSING: frozenset({State.DONE}),
    State.DONE: frozenset(),
    State.REFUSED: frozenset(),
}


class EndReason(enum.Enum):
    """Why an accepted session ended; ``ok`` only when the peer closed its stream."""

    PEER_CLOSED = "peer closed the stream"
    MALFORMED = "malformed stream"
    VANISHED = "peer vanished"
    IDLE = "timed out"
    STALLED = "stalled"
    SHUTDOWN = "server shut down"
    RENDER_FAILED = "render failed"
    WORKER_DIED = "render worker died"
    OUTPUT_FAILED = "writing the outputs failed"
    INTERNAL = "internal error"


@dataclass(frozen=True)
class Ending:
    reason: EndReason
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.reason is EndReason.PEER_CLOSED

    def __str__(self) -> str:
        if self.reason is EndReason.PEER_CLOSED:
            return self.reason.value + (f"; {self.detail}" if self.detail else "")
        if self.reason is EndReason.IDLE:
            return f"{self.detail}: timed out" if self.detail else self.reason.value
        return f"{self.reason.value}: {self.detail}" if self.detail else self.reason.value


class StateError(RuntimeError):
    """A transition the table does not allow: a bug in the session code, not the peer's fault."""


class SessionLifecycle:
    """Holds a session's `State` and `Ending`; every change goes through `advance` or `end`."""

    def __init__(self) -> None:
        self.state = State.HANDSHAKE
        self.ending: Ending | None = None

    def advance(self, new: State) -> None:
        if new not in TRANSITIONS[self.state]:
            raise StateError(f"a session cannot go from {self.state.name} to {new.name}")
        self.state = new

    def end(self, reason: EndReason, detail: str = "") -> None:
        """Record why the session ends (the first call wins) and move it to CLOSING."""
        if self.ending is None:
            self.ending = Ending(reason, detail)
        if self.state in (State.STREAMING, State.DRAINING):
            self.advance(State.CLOSING)

    @property
    def accepted(self) -> bool:
        return self.state in (State.STREAMING, State.DRAINING, State.CLOSING, State.DONE)
