"""CPU time per thread of this process while a block runs: where the work went (Linux /proc).

On a machine that other processes keep busy, wall-clock rates say more about the neighbours
than about the code; the CPU time each thread spent barely depends on them.  `ThreadCpu`
samples every thread's user+system time from ``/proc/self/task`` while the block runs (a
thread's count is lost when it ends, so it is read every `period_s` and at the end) and sums
it by role: the Python thread's name (``MainThread``, ``decode``, ``track``, ...), else the
OS thread's name (MediaPipe's graph threads are ``drishti``).
"""

from __future__ import annotations

import os
import threading
from collections import defaultdict
from pathlib import Path

_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 0.01
_TASKS = Path("/proc/self/task")


def _thread_cpu_s() -> dict[int, tuple[str, float]]:
    """tid -> (OS thread name, user+system seconds) for every live thread of this process."""
    out = {}
    for task in _TASKS.iterdir() if _TASKS.is_dir() else ():
        try:
            stat = (task / "stat").read_text()
            comm = (task / "comm").read_text().strip()
        except OSError:  # the thread ended meanwhile
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state is fields[0]
        out[int(task.name)] = (comm, (int(fields[11]) + int(fields[12])) * _TICK_S)
    return out


class ThreadCpu:
    """``with ThreadCpu() as cpu: ...``; then ``cpu.by_role`` maps a role to the CPU seconds spent in the block."""

    def __init__(self, period_s: float = 0.05):
        self.period_s = period_s
        self.by_role: dict[str, float] = {}
        self._start: dict[int, float] = {}
        self._last: dict[int, tuple[str, float]] = {}
        self._done = threading.Event()
        self._sampler = threading.Thread(target=self._run, name="cpu-sampler", daemon=True)

    def _sample(self) -> None:
        names = {t.native_id: t.name for t in threading.enumerate()}
        for tid, (comm, cpu) in _thread_cpu_s().items():
            if names.get(tid) != "cpu-sampler":
                self._last[tid] = (names.get(tid, comm), cpu)

    def _run(self) -> None:
        while not self._done.wait(self.period_s):
            self._sample()

    def __enter__(self) -> "ThreadCpu":
        self._start = {tid: cpu for tid, (_, cpu) in _thread_cpu_s().items()}
        self._sampler.start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        self._sampler.join()
        self._sample()
        totals: dict[str, float] = defaultdict(float)
        for tid, (role, cpu) in self._last.items():
            totals[role] += cpu - self._start.get(tid, 0.0)
        self.by_role = dict(totals)

    @property
    def available(self) -> bool:
        return _TASKS.is_dir()
