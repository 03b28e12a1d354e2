"""The server's session events: the seam through which things outside rendering watch live sessions.

A live session tells `SessionEvents` three things, on the server's event loop, in order:
``opened`` (its id and header, once accepted), ``frame`` (every frame's wire bytes, as they are
decoded, before rendering), ``closed`` (once, with the reason).  Listeners (the browser viewer,
`synthesizer.web`) subscribe with `add`; they must not block (they queue and return).  A listener
that raises is logged and dropped from that call only: it never ends a session or another listener.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Protocol

from protocol.header import SessionHeader

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SessionInfo:
    """An accepted live session: its id, the header as parsed and as sent (``raw``), the peer."""

    session_id: str
    header: SessionHeader
    raw: bytes
    peer: str = ""
    opened_at: float = field(default_factory=time.time)


class SessionListener(Protocol):
    def session_opened(self, info: SessionInfo) -> None: ...

    def session_frame(self, session_id: str, index: int, raw: bytes) -> None: ...

    def session_closed(self, session_id: str, reason: str) -> None: ...


class SessionEvents:
    """Fans each live session's events out to the listeners (all calls on the server's loop)."""

    def __init__(self) -> None:
        self._listeners: list[SessionListener] = []

    def add(self, listener: SessionListener) -> None:
        self._listeners.append(listener)

    def remove(self, listener: SessionListener) -> None:
        if listener in self._listeners:
            self._listeners.remove(listener)

    def opened(self, info: SessionInfo) -> None:
        self._each("session_opened", info)

    def frame(self, session_id: str, index: int, raw: bytes) -> None:
        self._each("session_frame", session_id, index, raw)

    def closed(self, session_id: str, reason: str) -> None:
        self._each("session_closed", session_id, reason)

    def _each(self, method: str, *args) -> None:
        for listener in list(self._listeners):
            try:
                getattr(listener, method)(*args)
            except Exception:  # a watcher's bug must not end the session it watches
                log.exception("session listener %s.%s failed", type(listener).__name__, method)
