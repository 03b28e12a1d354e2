"""synthesizer.render_pool: render worker processes start and stop as told."""

from __future__ import annotations

import asyncio
import logging

from synthesizer.render_pool import RenderPool

# Pool starts and stops: before the reaping was serialised, about one worker stop in five was
# logged as a hang and the (already reaped) process "killed", so ten stops showed it about nine
# times in ten (two runs of this test in three).
ROUNDS = 5
WORKERS = 2


async def _start_and_stop() -> list[int | None]:
    pool = RenderPool((64, 48, "fxaa"), WORKERS, "process")
    await pool.start()
    handles = list(pool.workers)
    await pool.close()
    return [h._process.exitcode for h in handles]


def test_stopped_worker_processes_end_cleanly_and_are_not_taken_for_hung(caplog):
    caplog.set_level(logging.INFO, logger="synthesizer")
    codes = [code for _ in range(ROUNDS) for code in asyncio.run(_start_and_stop())]
    assert codes == [0] * (ROUNDS * WORKERS)  # each ended by itself: none killed
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert errors == []


def test_the_fork_servers_preload_holds_the_face_and_what_draws_it():
    """What the fork server imports (WORKER_MODULE) leaves the face, its rig and its interpreter loaded,
    so that every worker forked from it shares them, and none of the face build's libraries."""
    import subprocess
    import sys

    from protocol.asset_dir import PROJECT_ROOT
    from synthesizer.render_pool import WORKER_MODULE

    code = f"""
import importlib, sys
importlib.import_module({WORKER_MODULE!r})
from synthesizer import pipeline
print(pipeline.default_interpreter.cache_info().currsize, pipeline.default_rig.cache_info().currsize)
print("moderngl" in sys.modules, "synthesizer.worker" in sys.modules)
"""
    subprocess.run([sys.executable, "-c", "from synthesizer.face_model import default_face_model; "
                    "default_face_model()"], check=True, timeout=120, cwd=PROJECT_ROOT)  # the cache is warm
    out = subprocess.run([sys.executable, "-c", code + 'print("trimesh" in sys.modules)'], check=True, timeout=120,
                         cwd=PROJECT_ROOT, capture_output=True, text=True).stdout.split()
    assert out == ["1", "1", "True", "True", "False"]
