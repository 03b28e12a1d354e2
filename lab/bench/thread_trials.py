"""The analyzer's thread trials (issue 13), each through `lab.bench.analyzer`:
``python -m lab.bench.thread_trials TRIAL [lab.bench.analyzer's arguments]``.

Research, not shipped (README, "Performance (analyzer)", the eighth sitting).  Run a trial and
``default`` alternately, each in a process of its own (a trial changes this process's threads),
and compare the bench's figures:

* ``default``: the analyzer as shipped.
* ``opencv-pool``: OpenCV's own thread pool left on, as before `analyzer.capture.opencv_on_one_thread`.
* ``graph-alone``: MediaPipe's graph threads and the landmarker's caller on core 0, every other
  thread (decoding, FFmpeg's, measuring, sending) on core 1.
* ``rest-on-one``: every other thread on core 1, the graph and its caller free on both cores.

The floor's landmarker gets the same placement as the analyzer's (both are `FaceTracker`s).
"""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

from lab.bench.analyzer import GRAPH_THREADS
from lab.bench.analyzer import main as analyzer_bench

TRIALS = ("default", "opencv-pool", "graph-alone", "rest-on-one")


def _graph_thread_ids() -> list[int]:
    tasks = Path("/proc/self/task")
    return [int(t.name) for t in tasks.iterdir() if (t / "comm").read_text().strip() == GRAPH_THREADS]


def place_threads(graph_cores: set[int], other_cores: set[int]) -> None:
    """From now on: each `FaceTracker`'s graph threads and the thread calling it on ``graph_cores``;
    the threads made after it starts (they inherit the maker's cores) on ``other_cores``."""
    from analyzer import tracker

    start, landmark = tracker.FaceTracker.__init__, tracker.FaceTracker.landmark

    def placed_start(self, *args, **kwargs):
        os.sched_setaffinity(0, other_cores)  # the maker, and every thread it makes later
        start(self, *args, **kwargs)
        for tid in _graph_thread_ids():
            os.sched_setaffinity(tid, graph_cores)
        self._placed_callers = set()

    def placed_landmark(self, *args, **kwargs):
        if threading.get_native_id() not in self._placed_callers:
            os.sched_setaffinity(0, graph_cores)
            self._placed_callers.add(threading.get_native_id())
        return landmark(self, *args, **kwargs)

    tracker.FaceTracker.__init__, tracker.FaceTracker.landmark = placed_start, placed_landmark


def apply(trial: str) -> None:
    if trial == "opencv-pool":
        from analyzer import daemon

        daemon.opencv_on_one_thread = lambda: None
    elif trial in ("graph-alone", "rest-on-one"):
        if len(os.sched_getaffinity(0)) < 2:
            raise SystemExit("thread_trials: these trials need two cores")
        first, second = sorted(os.sched_getaffinity(0))[:2]
        place_threads({first} if trial == "graph-alone" else {first, second}, {second})


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in TRIALS:
        print(f"usage: python -m lab.bench.thread_trials {{{','.join(TRIALS)}}} [lab.bench.analyzer arguments]",
              file=sys.stderr)
        return 2
    apply(argv[0])
    print(f"trial: {argv[0]}")
    return analyzer_bench(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
