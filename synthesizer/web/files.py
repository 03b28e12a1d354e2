"""What the viewer's HTTP side serves: the page, its modules, three.js (from npm), the avatar.

Only these, by an allow-list of folders and file types, resolved inside their folder: no path
from a request reaches the file system outside them.  Files are read once and kept (the whole
set is a few MB: three.js is most of it).
"""

from __future__ import annotations

import re
from pathlib import Path, PurePosixPath

WEB_DIR = Path(__file__).resolve().parent
STATIC_DIR = WEB_DIR / "static"
THREE_DIR = WEB_DIR / "node_modules" / "three"
THREE_SERVED = ("build", "examples/jsm")  # three.module.js, three.core.js; GLTFLoader and its utils
NATS_WS_DIR = WEB_DIR / "node_modules" / "nats.ws"  # the NATS client the page watches a broker with (one ES module)
CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".css": "text/css; charset=utf-8", ".json": "application/json", ".glb": "model/gltf-binary"}
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


class WebAssetsMissing(RuntimeError):
    """three.js (npm) is not installed where the page expects it."""


def check_installed() -> None:
    """Raise `WebAssetsMissing`, with the fix, unless the page's npm packages are there."""
    if not (THREE_DIR / "build" / "three.module.js").is_file():
        raise WebAssetsMissing(f"three.js is not installed in {THREE_DIR.parent}: run `make setup` "
                               f"(it runs `npm ci` in {WEB_DIR.relative_to(WEB_DIR.parents[1])}; needs node and npm)")


class Files:
    """URL path -> (body, content type) for the page's files; None for anything else."""

    def __init__(self, extra: dict[str, tuple[bytes, str]] | None = None):
        self._cache: dict[str, tuple[bytes, str] | None] = dict(extra or {})

    def get(self, url_path: str) -> tuple[bytes, str] | None:
        if url_path not in self._cache:
            self._cache[url_path] = self._read(url_path)
        return self._cache[url_path]

    @staticmethod
    def _read(url_path: str) -> tuple[bytes, str] | None:
        if url_path in ("/", "/index.html"):
            return _load(STATIC_DIR / "index.html")
        parts = PurePosixPath(url_path).parts
        if len(parts) == 3 and parts[1] == "app":
            return _load(STATIC_DIR / parts[2])
        if len(parts) > 3 and parts[1:3] == ("vendor", "three"):
            rel = "/".join(parts[3:])
            if any(rel.startswith(prefix + "/") for prefix in THREE_SERVED):
                return _load(THREE_DIR.joinpath(*parts[3:]), base=THREE_DIR)
        if parts[1:] == ("vendor", "nats.ws", "esm", "nats.js"):
            return _load(NATS_WS_DIR / "esm" / "nats.js", base=NATS_WS_DIR)
        return None


def _load(path: Path, base: Path = STATIC_DIR) -> tuple[bytes, str] | None:
    kind = CONTENT_TYPES.get(path.suffix)
    if kind is None or not all(_NAME.match(p) and p not in (".", "..") for p in path.relative_to(base).parts):
        return None
    try:
        resolved = path.resolve(strict=True)
        resolved.relative_to(base.resolve())  # a symlink out of the folder is not served
        return resolved.read_bytes(), kind
    except (OSError, ValueError):
        return None
