"""The shared real data (``../shared/data`` beside the project root): the one place that knows where.

Never committed; what needs it (the experiments, the benches' real clips, the pose evaluation,
the tests on real photos) skips with a reason when it is absent.
"""

from __future__ import annotations

import sys
from pathlib import Path

from protocol.asset_dir import PROJECT_ROOT

SHARED_DATA = PROJECT_ROOT.parent / "shared" / "data"


def shared_data_root() -> Path | None:
    """``../shared/data`` if it is there, else None."""
    return SHARED_DATA if SHARED_DATA.is_dir() else None


ABSENT = "../shared/data is absent (the photo sets live there)"


def shared_data_or_say(prog: str) -> Path | None:
    """`shared_data_root`, or None after the one line on stderr that a lab command ``prog`` ends with."""
    root = shared_data_root()
    if root is None:
        print(f"{prog}: {ABSENT}", file=sys.stderr)
    return root
