import os
import subprocess
import sys
import textwrap

import pytest

from protocol.asset_dir import PROJECT_ROOT


def _run(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                          cwd=PROJECT_ROOT, env=dict(os.environ, PYTHONPATH=str(PROJECT_ROOT))).stdout


def test_an_unknown_trial_is_a_usage_line():
    from lab.bench.thread_trials import main

    assert main(["faster"]) == 2


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="OpenCV's pool needs two cores")
def test_the_opencv_pool_trial_leaves_the_pool_on():
    code = ("import cv2; from lab.bench.thread_trials import apply; apply('opencv-pool'); "
            "from analyzer import daemon; daemon.opencv_on_one_thread(); print(cv2.getNumThreads())")
    assert int(_run(code)) > 1


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores")
def test_graph_alone_puts_the_graph_and_its_caller_on_one_core_and_the_rest_on_the_other():
    # as in the pipeline: the main thread makes the tracker, a thread of its own calls it, and the
    # main thread makes the other threads (decoding, sending) after that
    code = textwrap.dedent("""
        import os, threading
        import numpy as np
        from lab.bench.thread_trials import apply, _graph_thread_ids
        apply("graph-alone")
        from analyzer.pipeline import video_tracker
        tracker = video_tracker(False).__enter__()
        def call():
            tracker.landmark(tracker.prepare(np.zeros((64, 64, 3), np.uint8)), 0.0)
            print("caller", sorted(os.sched_getaffinity(0)))
        caller = threading.Thread(target=call)
        caller.start(); caller.join()
        later = threading.Thread(target=lambda: print("other", sorted(os.sched_getaffinity(0))))
        later.start(); later.join()
        print("graph", sorted({c for tid in _graph_thread_ids() for c in os.sched_getaffinity(tid)}))
    """)
    lines = dict(line.split(" ", 1) for line in _run(code).splitlines() if line.split(" ", 1)[0] in ("other", "caller", "graph"))
    first, second = sorted(os.sched_getaffinity(0))[:2]
    assert lines["graph"] == lines["caller"] == f"[{first}]"
    assert lines["other"] == f"[{second}]"
