"""The live preview's newest frame per session, shared between the threads that receive rendered
frames and the preview server.

It never queues: a slow viewer skips frames, the video never does.  Apart from `sinks` (which
imports PyAV and the mesh's tables) because the server holds it and never renders.
"""

from __future__ import annotations

import logging
import threading

import numpy as np

log = logging.getLogger(__name__)


class PreviewHub:
    """Newest frame per live session, shared between render threads and the preview server."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._frames: dict[str, tuple[int, np.ndarray | None]] = {}
        self._listeners: list = []  # callables(session_id) run on every publish (thread-safe wakeups)

    def open(self, session_id: str) -> None:
        with self._lock:
            self._frames[session_id] = (-1, None)

    def close(self, session_id: str) -> None:
        with self._lock:
            self._frames.pop(session_id, None)
        self._notify(session_id)

    def publish(self, session_id: str, index: int, image: np.ndarray) -> None:
        with self._lock:
            if session_id not in self._frames:
                return
            self._frames[session_id] = (index, image)
        self._notify(session_id)

    def sessions(self) -> list[str]:
        with self._lock:
            return sorted(self._frames)

    def newest(self, session_id: str) -> tuple[int, np.ndarray | None] | None:
        """(frame index, BGR image) of the newest frame, (-1, None) before the first, None if gone."""
        with self._lock:
            return self._frames.get(session_id)

    def add_listener(self, callback) -> None:
        self._listeners.append(callback)

    def remove_listener(self, callback) -> None:
        if callback in self._listeners:
            self._listeners.remove(callback)

    def _notify(self, session_id: str) -> None:
        for cb in list(self._listeners):
            try:
                cb(session_id)
            except Exception:  # a dead listener must not break rendering
                log.exception("preview listener failed")
