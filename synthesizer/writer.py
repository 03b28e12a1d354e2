"""The writer thread of a render engine: sinks write (videos encode) here, in order, while the
next frame is drawn.

One thread runs the jobs handed to it one at a time, in the order they came; the queue is
short (`DEPTH` frames), so a renderer that gets ahead of its encoder waits (no frame is
dropped, memory stays bounded).  The jobs' own failures are theirs to handle: a job that
raises anyway is logged and the thread carries on with the next.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable

log = logging.getLogger(__name__)

DEPTH = 2  # frames drawn but not yet written: enough to keep drawing while one encodes


class SinkWriter:
    def __init__(self, depth: int = DEPTH, name: str = "sink-writer"):
        self._jobs: queue.Queue = queue.Queue(maxsize=depth)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, job: Callable[[], None]) -> None:
        """Run ``job`` after every job put before it (waits while the queue is full)."""
        if not self._thread.is_alive():
            raise RuntimeError("the sink writer has stopped")
        self._jobs.put(job)

    def drain(self) -> None:
        """Wait until every job put so far has run."""
        self._jobs.join()

    def close(self) -> None:
        """Run what is queued, then end the thread."""
        if self._thread.is_alive():
            self._jobs.put(None)
            self._thread.join()

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                job()
            except Exception:
                log.exception("a sink writer job failed")
            finally:
                self._jobs.task_done()
