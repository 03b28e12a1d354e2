"""Built faces kept on disk, so that a process which renders does not import what a build needs.

Building the face (`face_build`) takes 0.05 s, but the libraries it needs take 0.55 s to import
(trimesh with networkx and scipy.spatial, matplotlib's polygon test), and every process that
renders used to pay that at its start: each render worker's fork server, each replay. A built
`FaceModel` is a few arrays and numbers, so it is kept as an .npz in `CACHE_DIR`, named by
`face_key`: a hash of the canonical face it is built from, of every file of the `synthesizer` and
`protocol` packages (any change of code builds it again, which is cheaper than keeping a list of the
modules a build depends on right) and of the versions of the libraries the build uses.

A file that is missing, unreadable or of another layout is built again and rewritten (written to a
temporary name first, then renamed: two workers that build at once each leave a whole file), and the
files of other keys are removed; where it cannot be written (a read-only install) the face is built at
each start, as before.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import logging
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

import protocol
import synthesizer
from protocol.asset_dir import PROJECT_ROOT
from protocol.canonical_face import CanonicalFace, load_canonical_face

from .face_model import Eye, FaceModel

log = logging.getLogger(__name__)

CACHE_DIR = PROJECT_ROOT / ".cache"
LAYOUT = 1  # of the .npz below; a new one names new files
BUILD_LIBRARIES = ("numpy", "scipy", "trimesh")
_ARRAYS = ("vertices", "faces", "colors", "head_centre", "coarse_faces", "coarse_colors", "medium_faces")


def cached_or_built(cache_dir: Path = CACHE_DIR, canonical: CanonicalFace | None = None) -> FaceModel:
    """The face built from ``canonical`` (default: the tracker's), read from ``cache_dir`` when it was
    built before with the same code, else built and written there."""
    canonical = canonical or load_canonical_face()
    path = Path(cache_dir) / f"face-{face_key(canonical)[:24]}.npz"
    try:
        return load_face(path)
    except FileNotFoundError:
        pass
    except (OSError, EOFError, ValueError, TypeError, KeyError, zipfile.BadZipFile) as exc:  # damaged
        log.warning("%s: unreadable (%s); building the face again", path, exc)
    from .face_build import build_face_model  # only now: its imports are what the cache saves

    model = build_face_model(canonical)
    try:
        save_face(model, path)
    except OSError as exc:
        log.debug("built face not cached at %s: %s", path, exc)
    else:
        _drop_others(path)
    return model


def _drop_others(kept: Path) -> None:
    """Faces cached for other keys (code since changed) go: one file in the cache, not one per change."""
    for other in kept.parent.glob("face-*.npz"):
        if other != kept:
            try:
                other.unlink()
            except OSError:
                pass  # another process's to remove, or gone already


def face_key(canonical: CanonicalFace) -> str:
    """sha256 of what a built face depends on: the canonical mesh, the code, the build's libraries."""
    h = hashlib.sha256(f"layout {LAYOUT}\n".encode())
    for array in (canonical.vertices, canonical.triangles):
        h.update(np.ascontiguousarray(array).tobytes())
    for package in (protocol, synthesizer):
        root = Path(package.__file__).parent
        for path in _package_files(root):
            h.update(str(path.relative_to(root.parent)).encode() + b"\0" + path.read_bytes())
    for name in BUILD_LIBRARIES:
        h.update(f"{name} {importlib.metadata.version(name)}\n".encode())
    return h.hexdigest()


def _package_files(root: Path) -> list[Path]:
    """Every file of a package and of its subpackages (folders with an __init__.py; not the web
    viewer's node_modules), in a fixed order."""
    files = []
    for entry in sorted(root.iterdir()):
        if entry.is_file() and entry.suffix != ".pyc":
            files.append(entry)
        elif entry.is_dir() and (entry / "__init__.py").is_file():
            files.extend(_package_files(entry))
    return files


def save_face(model: FaceModel, path: Path) -> None:
    """``model`` as one .npz at ``path``, whole or not at all."""
    meta = {  # numbers as Python's (a numpy integer is not JSON); floats round-trip exactly
        "face_vertices": _slice(model.face_vertices), "cavity_back": _slice(model.cavity_back),
        "cavity_jaw": _slice(model.cavity_jaw), "feature_vertices": {k: int(v) for k, v in model.feature_vertices.items()},
        "fapu": {k: float(v) for k, v in model.fapu.items()},
        "eyes": [{"side": e.side, "centre": e.centre.tolist(), "radius": float(e.radius),
                  "front_vertex": int(e.front_vertex), "vertices": _slice(e.vertices)} for e in model.eyes],
        "none": [name for name in _ARRAYS if getattr(model, name) is None],
    }
    arrays = {name: getattr(model, name) for name in _ARRAYS if getattr(model, name) is not None}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.stem, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would keep it from a server run as another user
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def load_face(path: Path) -> FaceModel:
    """The `FaceModel` `save_face` wrote at ``path``."""
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        arrays = {name: None if name in meta["none"] else data[name] for name in _ARRAYS}
    eyes = tuple(Eye(e["side"], np.array(e["centre"]), e["radius"], e["front_vertex"], slice(*e["vertices"]))
                 for e in meta["eyes"])
    return FaceModel(arrays["vertices"], arrays["faces"], arrays["colors"], slice(*meta["face_vertices"]), eyes,
                     slice(*meta["cavity_back"]), slice(*meta["cavity_jaw"]), meta["feature_vertices"], meta["fapu"],
                     arrays["head_centre"], arrays["coarse_faces"], arrays["coarse_colors"], arrays["medium_faces"])


def _slice(s: slice) -> list[int]:
    return [int(s.start), int(s.stop)]
