"""A face read from the cache is the face a build gives, field for field; the cache is rebuilt when
what the face depends on changes or its file is damaged, and a process that renders a cached face
imports none of the build's libraries."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from protocol.asset_dir import PROJECT_ROOT
from protocol.canonical_face import load_canonical_face
from synthesizer import face_build, face_cache
from synthesizer.face_cache import cached_or_built, face_key, load_face, save_face


def _assert_same_face(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "eyes":
            for ex, ey in zip(x, y, strict=True):
                assert (ex.side, ex.radius, ex.front_vertex, ex.vertices) == (ey.side, ey.radius, ey.front_vertex,
                                                                              ey.vertices)
                np.testing.assert_array_equal(ex.centre, ey.centre)
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y, f.name


@pytest.fixture(scope="module")
def built():
    return face_build.build_face_model()


def test_a_saved_face_reads_back_as_built(built, tmp_path):
    save_face(built, tmp_path / "face.npz")
    _assert_same_face(load_face(tmp_path / "face.npz"), built)


def test_the_first_call_builds_and_writes_the_next_reads(built, tmp_path, monkeypatch):
    first = cached_or_built(tmp_path)
    _assert_same_face(first, built)
    assert len(list(tmp_path.glob("face-*.npz"))) == 1 and not list(tmp_path.glob("*.tmp"))

    def no_build(*args, **kwargs):
        raise AssertionError("built again although cached")

    monkeypatch.setattr(face_build, "build_face_model", no_build)
    _assert_same_face(cached_or_built(tmp_path), built)


def _cut(data: bytes) -> bytes:
    return data[:1000]


def _flipped(data: bytes) -> bytes:
    rng = np.random.default_rng(0)
    damaged = np.frombuffer(data, np.uint8).copy()
    where = rng.integers(0, len(damaged), 20)
    damaged[where] ^= 0xFF
    return damaged.tobytes()


def _junk_after_a_cut(data: bytes) -> bytes:
    return data[:len(data) // 2] + bytes(range(100))


@pytest.mark.parametrize("damage", [_cut, _flipped, _junk_after_a_cut])
def test_a_damaged_file_is_built_again_and_rewritten(built, tmp_path, damage):
    cached_or_built(tmp_path)
    (path,) = tmp_path.glob("face-*.npz")
    path.write_bytes(damage(path.read_bytes()))
    _assert_same_face(cached_or_built(tmp_path), built)
    _assert_same_face(load_face(path), built)


def test_the_key_follows_the_canonical_face_the_code_and_the_libraries(monkeypatch):
    canonical = load_canonical_face()
    key = face_key(canonical)
    assert face_key(canonical) == key  # the same inputs, the same file
    moved = dataclasses.replace(canonical, vertices=canonical.vertices + 1e-9)
    assert face_key(moved) != key
    monkeypatch.setattr(face_cache, "LAYOUT", face_cache.LAYOUT + 1)
    assert face_key(canonical) != key
    monkeypatch.undo()
    real_version = face_cache.importlib.metadata.version
    monkeypatch.setattr(face_cache.importlib.metadata, "version",
                        lambda name: "0" if name == "trimesh" else real_version(name))
    assert face_key(canonical) != key


def test_a_face_cached_for_other_code_is_removed_when_the_new_one_is_written(built, tmp_path, monkeypatch):
    cached_or_built(tmp_path)
    (old,) = tmp_path.glob("face-*.npz")
    monkeypatch.setattr(face_cache, "LAYOUT", face_cache.LAYOUT + 1)  # as a change of code would
    cached_or_built(tmp_path)
    (new,) = tmp_path.glob("face-*.npz")
    assert new != old


def test_the_key_covers_every_module_of_both_packages():
    files = {str(p.relative_to(PROJECT_ROOT)) for root in ("protocol", "synthesizer")
             for p in face_cache._package_files(PROJECT_ROOT / root)}
    for module in ("synthesizer/face_build.py", "synthesizer/mesh_ops.py", "synthesizer/deformation.py",
                   "synthesizer/eyeball.py", "protocol/feature_points.py", "protocol/model/model.py"):
        assert module in files
    assert not any("node_modules" in f or "__pycache__" in f for f in files)


def test_an_unwritable_cache_still_gives_the_face(built, tmp_path):
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    _assert_same_face(cached_or_built(blocked / "cache"), built)


def test_a_renderer_with_a_cached_face_imports_none_of_the_build(tmp_path):
    code = f"""
import sys
from pathlib import Path
from synthesizer import face_cache
face_cache.cached_or_built(Path({str(tmp_path)!r}))  # fills the cache
"""
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, cwd=PROJECT_ROOT)
    code = f"""
import sys
from pathlib import Path
from synthesizer import face_cache
from synthesizer.pipeline import FaceAnimator
face = face_cache.cached_or_built(Path({str(tmp_path)!r}))
FaceAnimator(face)
print(*(name in sys.modules for name in ("trimesh", "matplotlib", "scipy.spatial", "networkx")))
"""
    out = subprocess.run([sys.executable, "-c", code], check=True, timeout=120, cwd=PROJECT_ROOT,
                         capture_output=True, text=True).stdout.split()
    assert out == ["False"] * 4
