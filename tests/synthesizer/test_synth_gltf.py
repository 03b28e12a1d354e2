"""The avatar GLB: its morph targets rebuild the synthesizer's own deformation, its description
rebuilds the synthesis map, the Khronos validator finds nothing wrong, and the CLI writes it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pygltflib as gl
import pytest

from protocol.pose_convention import rotation_matrix
from synthesizer.deformation import rotate_head
from synthesizer.gltf_export import build_glb, parts, read_description
from synthesizer.default_model import default_fingerprint
from synthesizer.pipeline import FaceAnimator
from synthesizer.web.files import WEB_DIR

VALIDATOR = WEB_DIR / "node_modules" / "gltf-validator"
_TYPES = {"SCALAR": 1, "VEC3": 3}
_DTYPES = {gl.FLOAT: np.float32, gl.UNSIGNED_INT: np.uint32, gl.UNSIGNED_SHORT: np.uint16}


@pytest.fixture(scope="module")
def animator():
    return FaceAnimator()


@pytest.fixture(scope="module")
def glb(animator):
    return build_glb(animator.face, animator.rig, animator.synthesizer, default_fingerprint())


def _view(gltf, blob, index, dtype, count, width):
    v = gltf.bufferViews[index]
    return np.frombuffer(blob, dtype, count * width, v.byteOffset).reshape(count, width)


def accessor(gltf, blob, index) -> np.ndarray:
    """An accessor's values, sparse ones expanded (what any glTF reader does)."""
    a = gltf.accessors[index]
    width = _TYPES[a.type]
    out = np.zeros((a.count, width), np.float64)
    if a.bufferView is not None:
        out[:] = _view(gltf, blob, a.bufferView, _DTYPES[a.componentType], a.count, width)
    if a.sparse is not None:
        s = a.sparse
        rows = _view(gltf, blob, s.indices.bufferView, _DTYPES[s.indices.componentType], s.count, 1).ravel()
        out[rows] = _view(gltf, blob, s.values.bufferView, np.float32, s.count, width)
    return out


def world_offsets(gltf) -> dict[str, np.ndarray]:
    """Each mesh node's translation from the scene root (m); no node is rotated in the file."""
    parent = {c: i for i, n in enumerate(gltf.nodes) for c in n.children}
    out = {}
    for i, node in enumerate(gltf.nodes):
        if node.mesh is not None:
            t, j = np.zeros(3), i
            while j is not None:
                assert gltf.nodes[j].rotation is None
                t += np.asarray(gltf.nodes[j].translation or [0, 0, 0])
                j = parent.get(j)
            out[node.name] = t
    return out


def test_morph_targets_rebuild_the_deformation_exactly(glb, animator):
    gltf = gl.GLTF2.load_from_bytes(glb)
    blob = gltf.binary_blob()
    pieces = read_description(glb)["pieces"]
    column = {p["target"]: k for k, p in enumerate(pieces)}
    offsets = world_offsets(gltf)
    rng = np.random.default_rng(7)
    rig = animator.rig
    for trial in range(4):  # values across every piece of every table, negative ones and beyond the ends
        values = {fap: float(v) for fap, v in zip(rig.faps, rng.uniform(-1800, 2200, len(rig.faps)))}
        expected = rig.deform(values)
        f = rig.piece_vector(values)
        for part in parts(animator.face, rig):
            mesh = next(m for m in gltf.meshes if m.name == part.name)
            prim = mesh.primitives[0]
            v = accessor(gltf, blob, prim.attributes.POSITION) + offsets[part.name]
            for name, target in zip((mesh.extras or {}).get("targetNames", []), prim.targets or []):
                k = column[name]
                v += f[k] / pieces[k]["scale"] * accessor(gltf, blob, target["POSITION"])
            err = np.abs(v * 100 - expected[part.vertices]).max()
            assert err < 1e-4, (trial, part.name, err)  # cm; the face is ~17 cm tall


def test_the_head_node_turns_the_face_as_the_synthesizer_does(glb, animator):
    d = read_description(glb)
    gltf = gl.GLTF2.load_from_bytes(glb)
    head = next(n for n in gltf.nodes if n.name == d["pose"]["node"])
    r = np.asarray(rotation_matrix(25.0, -12.0, 8.0))
    frontal = animator.face.vertices
    # a node's rotation turns its subtree about the node's own origin: the head node sits at the pivot
    by_node = (frontal * 0.01 - head.translation) @ r.T + head.translation
    assert np.allclose(by_node * 100, rotate_head(frontal, r, animator.face.head_centre), atol=1e-9)


def test_the_description_rebuilds_the_synthesis_map(glb, animator):
    d = read_description(glb)
    assert d["model_fingerprint"] == default_fingerprint().hex()
    s = d["synthesis"]
    amplitude, combine, one_way = (np.asarray(s[k]) for k in ("amplitude", "combine", "one_way"))
    assert np.allclose(amplitude, (np.asarray(s["apex"]) - np.asarray(s["neutral"])) * np.asarray(s["gain"]))
    rng = np.random.default_rng(3)
    for p in [*np.eye(6) * 0.9 + 0.1 / 6, *rng.dirichlet(np.full(6, 0.4), 20)]:
        amps = p @ amplitude
        values = np.where(np.abs(amps) < s["rounding"], 0.0, amps) @ combine
        values = np.where(one_way, np.maximum(values, 0.0), values)
        want = animator.synthesizer.fap_values(p)
        assert np.allclose(values, [want[n] for n in s["fap_numbers"]], atol=1e-9)


@pytest.mark.skipif(shutil.which("node") is None or not VALIDATOR.is_dir(),
                    reason="node or the npm gltf-validator is not installed (make setup runs npm ci)")
def test_khronos_validator_finds_no_issue(glb, animator, tmp_path):
    path = tmp_path / "avatar.glb"
    path.write_bytes(glb)
    run = subprocess.run(["node", str(WEB_DIR / "validate_gltf.mjs"), str(path)], capture_output=True, text=True,
                         timeout=120)
    report = json.loads(run.stdout)
    issues = report["issues"]
    assert (issues["numErrors"], issues["numWarnings"]) == (0, 0), issues["messages"][:5]
    assert run.returncode == 0
    assert report["info"]["hasMorphTargets"]
    assert report["info"]["totalVertexCount"] == animator.face.n_vertices


def test_export_gltf_cli(tmp_path):
    out = tmp_path / "sub" / "face.glb"
    run = subprocess.run([sys.executable, "-m", "synthesizer", "export-gltf", str(out)], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    data = out.read_bytes()
    assert data[:4] == b"glTF" and read_description(data)["format"] == "ninebyte-avatar/1"
    blocked = tmp_path / "file"
    blocked.write_text("x")
    run = subprocess.run([sys.executable, "-m", "synthesizer", "export-gltf", str(blocked / "face.glb")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode != 0
    assert len(run.stderr.strip().splitlines()) == 1 and "face.glb" in run.stderr
