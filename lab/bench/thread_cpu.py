"""CPU time per thread of this process while a block runs: where the work went (Linux /proc).

On a machine that other processes keep busy, wall-clock rates say more about the neighbours
than about the code; the CPU time each thread spent barely depends on them.  `ThreadCpu`
samples every thread's CPU time from ``/proc/self/task`` while the block runs (a
thread's count is lost when it ends, so it is read every `period_s` and at the end) and sums
it by role: the Python thread's name (``MainThread``, ``decode``, ``track``, ...), else the
OS thread's name (MediaPipe's graph threads are ``drishti``).

It also reads how long each thread waited, runnable, for a core (``/proc/self/task/*/schedstat``,
where the kernel keeps it): on two cores shared by the landmarker's threads and the decoding and
measuring ones, that wait - not the interpreter lock - is where the analyzer's landmarker call
loses time against the landmarker alone (issue 13).
"""

from __future__ import annotations

import os
import threading
from collections import defaultdict
from pathlib import Path

_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 0.01
_TASKS = Path("/proc/self/task")


def _schedstat_s(task: Path) -> tuple[float, float] | None:
    """(seconds on a core, seconds runnable but waiting for one) from the kernel's scheduler
    accounting (nanoseconds); None where the kernel does not keep it."""
    try:
        on_cpu, waited = (task / "schedstat").read_text().split()[:2]
        return int(on_cpu) / 1e9, int(waited) / 1e9
    except (OSError, ValueError):
        return None


def _thread_cpu_s() -> dict[int, tuple[str, float, float]]:
    """tid -> (OS thread name, CPU seconds, runqueue-wait seconds) for every live thread.

    The CPU time is the scheduler's, in nanoseconds: the user+system ticks of ``stat`` count in
    10 ms steps, as coarse as a whole landmarker call, and a thread's share of a short run came
    out in multiples of them.  Without schedstat, the ticks (and no wait)."""
    out = {}
    for task in _TASKS.iterdir() if _TASKS.is_dir() else ():
        try:
            comm = (task / "comm").read_text().strip()
            sched = _schedstat_s(task)
            if sched is None:
                fields = (task / "stat").read_text().rsplit(")", 1)[1].split()  # after "pid (comm)"
                sched = ((int(fields[11]) + int(fields[12])) * _TICK_S, 0.0)
        except OSError:  # the thread ended meanwhile
            continue
        out[int(task.name)] = (comm, *sched)
    return out


class ThreadCpu:
    """``with ThreadCpu() as cpu: ...``; then ``cpu.by_role`` maps a role to the CPU seconds spent in
    the block, and ``cpu.waited_by_role`` to the seconds its threads waited for a core."""

    def __init__(self, period_s: float = 0.05):
        self.period_s = period_s
        self.by_role: dict[str, float] = {}
        self.waited_by_role: dict[str, float] = {}
        self._start: dict[int, tuple[float, float]] = {}
        self._last: dict[int, tuple[str, float, float]] = {}
        self._done = threading.Event()
        self._sampler = threading.Thread(target=self._run, name="cpu-sampler", daemon=True)

    def _sample(self) -> None:
        names = {t.native_id: t.name for t in threading.enumerate()}
        for tid, (comm, cpu, waited) in _thread_cpu_s().items():
            if names.get(tid) != "cpu-sampler":
                self._last[tid] = (names.get(tid, comm), cpu, waited)

    def _run(self) -> None:
        while not self._done.wait(self.period_s):
            self._sample()

    def __enter__(self) -> "ThreadCpu":
        self._start = {tid: (cpu, waited) for tid, (_, cpu, waited) in _thread_cpu_s().items()}
        self._sampler.start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        self._sampler.join()
        self._sample()
        totals: dict[str, float] = defaultdict(float)
        waits: dict[str, float] = defaultdict(float)
        for tid, (role, cpu, waited) in self._last.items():
            cpu0, waited0 = self._start.get(tid, (0.0, 0.0))
            totals[role] += cpu - cpu0
            waits[role] += waited - waited0
        self.by_role = dict(totals)
        self.waited_by_role = dict(waits)

    @property
    def available(self) -> bool:
        return _TASKS.is_dir()
