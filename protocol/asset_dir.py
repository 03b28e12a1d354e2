"""Where the pinned files fetched at set-up live (``.assets/`` at the project root), for both ends.

The tracker's model bundle (``face_landmarker.task``, which also holds the canonical face) is
not committed: ``python -m lab.assets fetch`` (``make setup``) downloads and checks it.  The
analyzer and the synthesizer only read it, through `asset_path`.
"""

from __future__ import annotations

from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent
ASSET_DIR = PROJECT_ROOT / ".assets"


class AssetError(RuntimeError):
    """An asset is missing or does not match its pinned hash."""


def asset_path(name: str) -> Path:
    """Path of a fetched asset; a clear error (with the fix) if it is not there."""
    path = ASSET_DIR / name
    if not path.is_file():
        raise AssetError(f"{path} is missing: run `make setup` (or `python -m lab.assets fetch`)")
    return path
