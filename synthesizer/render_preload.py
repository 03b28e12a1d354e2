"""What the render workers' fork server loads before it forks them (`render_pool.WORKER_MODULE`).

The worker's code, and the face with its deformation rig and FAP interpreter (`pipeline.default_interpreter`):
loaded once there, every worker forked from it starts with them and shares their pages, and a face
not yet in the cache (`face_cache`) is built once, by the fork server, not by each worker with
the build's libraries in its own memory.
"""

from __future__ import annotations

from .pipeline import default_interpreter
from .worker import process_main  # noqa: F401 - what each forked worker runs

try:
    default_interpreter()
except Exception:  # noqa: BLE001 - a worker builds it again and reports why (the fork server must live)
    pass
