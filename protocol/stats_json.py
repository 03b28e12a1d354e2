"""The statistics file both programs write (``--stats-json``), and the lab's summaries.

JSON, indented by two, one trailing newline.  Written whole or not at all: a temporary file
beside the target, then a rename, so a reader (or a full disk) never sees half a file; the
folder is made if it is missing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path


def write_stats_json(path: str | Path, stats: dict) -> None:
    """Write ``stats`` to ``path`` atomically (OSError if the folder or the disk refuses)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    try:
        part.write_text(json.dumps(stats, indent=2) + "\n")
        os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)
