import sys
import threading
import time

import pytest

from lab.bench.thread_cpu import ThreadCpu

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/task")


def _spin_then_wait(seconds: float, spent: list, release: threading.Event) -> None:
    start = time.thread_time()
    while time.thread_time() - start < seconds:
        pass
    spent.append(time.thread_time() - start)
    release.wait(10)  # alive until the block has ended: a thread's count is lost when it ends


def test_cpu_time_by_role_is_each_threads_own_to_the_millisecond():
    spent: list[float] = []
    release = threading.Event()
    spinner = threading.Thread(target=_spin_then_wait, args=(0.037, spent, release), name="spinner")
    sleeper = threading.Thread(target=release.wait, args=(10,), name="sleeper")
    try:
        with ThreadCpu() as cpu:
            spinner.start()
            sleeper.start()
            while not spent:
                time.sleep(0.005)
    finally:
        release.set()
        spinner.join()
        sleeper.join()
    # 37 ms is no multiple of the 10 ms ticks /proc's stat counts in: only the scheduler's
    # nanoseconds give it back to within a millisecond
    assert cpu.by_role["spinner"] == pytest.approx(spent[0], abs=0.001)
    assert cpu.by_role["sleeper"] < 0.002
    assert "cpu-sampler" not in cpu.by_role
    assert set(cpu.waited_by_role) == set(cpu.by_role)
