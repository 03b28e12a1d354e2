"""The avatar as binary glTF 2.0: the synthesizer's own face, with its FAP deformation as morph targets.

``python -m synthesizer export-gltf OUT.glb`` writes it; the browser viewer loads the same bytes
(`synthesizer.web`), so what others get is what the project itself draws with.

What is in the file (built from the synthesizer's objects, never from a copy of their numbers):

* the face model's parts as nodes, in metres (glTF's unit; the model is in cm), the face looking
  down +z (glTF's "front"): ``head`` (the pose pivot, `FaceModel.head_centre`) > ``face`` (skin,
  eye sockets, mouth back) > ``eye_left`` / ``eye_right`` (each at its eyeball centre) and ``jaw``
  (the jaw plate with the lower teeth, at the hinge its table turns about, `FaceRig.jaw_pivot`);
* one morph target per column of the deformation matrix B (`FaceRig.columns`): each FAP's table is
  piecewise linear, so a FAP has one target per piece, named ``<FAP name>[lo,hi]``; a target is
  B's column times its piece's ``scale``, so its weight is
  ``(clip(value, lo, hi) - clip(0, lo, hi)) / scale`` for the FAP's value in FAPU: weights of the
  face ``neutral + B @ f`` exactly (the jaw's arc included: its table is pieces of the arc).
  Targets are sparse accessors (only the vertices a piece moves) and carry normal deltas too;
* ``scenes[0].extras.ninebyte``: everything a receiver needs to drive it from the wire — the model
  fingerprint, the synthesis map (`FapSynthesizer.describe`), the frame layout
  (`protocol.frame.describe_layout`), the residual layer's layouts and basis
  (`protocol.residual.describe_layouts`, `protocol.model.residual`), how FAP values become table
  amplitudes (`FapInterpreter.describe`), the piece table, the pose convention and the camera.

Written with pygltflib (the glTF data model and GLB container); the geometry is numpy arrays.
"""

from __future__ import annotations

import inspect
import json
from dataclasses import dataclass

import numpy as np
import pygltflib as gl

from protocol.frame import describe_layout
from protocol.header import FLAG_RESIDUAL, HEADER_FIXED_SIZE, HEADER_MAGIC, FieldType
from protocol.residual import describe_layouts
from protocol.vocabulary import FAPS

from .deformation import FaceRig
from .face_model import FaceModel
from .interpretation import FapInterpreter
from .renderer import NormalEstimator, Renderer

METRES_PER_CM = 0.01
FORMAT = "ninebyte-avatar/1"
INFINITE_PIECE_SCALE = 1024.0  # FAPU: weight 1 of an end piece that runs on without limit
_NORMAL_EPS = 1e-7


@dataclass(frozen=True)
class Part:
    """One node's share of the face model: its vertices (indices into the model) and its pivot (cm)."""

    name: str
    parent: str
    vertices: np.ndarray
    pivot: np.ndarray


@dataclass(frozen=True)
class Piece:
    """One column of B as a morph target."""

    name: str
    fap: int
    lo: float
    hi: float
    scale: float

    def as_json(self) -> dict:
        finite = lambda v: v if np.isfinite(v) else None  # JSON has no infinity  # noqa: E731
        return {"target": self.name, "fap": self.fap, "lo": finite(self.lo), "hi": finite(self.hi), "scale": self.scale}


def pieces(rig: FaceRig) -> list[Piece]:
    """The morph targets, one per column of ``rig.B``, in column order."""
    out = []
    for fap, lo, hi in rig.columns():
        width = hi - lo if np.isfinite(hi - lo) else INFINITE_PIECE_SCALE
        sign = -1.0 if hi <= 0 else 1.0  # a piece below 0 grows as the value falls: weights stay >= 0
        out.append(Piece(f"{FAPS[fap].name}[{lo:g},{hi:g}]", fap, lo, hi, sign * width))
    return out


def parts(model: FaceModel, rig: FaceRig) -> list[Part]:
    """head/face (everything that is not an eyeball or the jaw plate), the two eyes, the jaw."""
    n = model.n_vertices
    owner = np.zeros(n, int)
    eyes = [(f"eye_{e.side}", np.arange(n)[e.vertices], e.centre) for e in model.eyes]
    jaw = ("jaw", np.arange(n)[model.cavity_jaw], rig.jaw_pivot)
    for i, (_, idx, _) in enumerate([*eyes, jaw], start=1):
        owner[idx] = i
    face = Part("face", "head", np.flatnonzero(owner == 0), np.zeros(3))
    return [face] + [Part(name, "face", idx, np.asarray(pivot, float)) for name, idx, pivot in [*eyes, jaw]]


def receiver_description(model: FaceModel, rig: FaceRig, synthesizer, fingerprint: bytes) -> dict:
    """``extras.ninebyte``: what a receiver needs to turn wire frames into morph weights and a pose."""
    camera = inspect.signature(Renderer).parameters  # the synthesizer's own camera: its defaults
    cm = lambda v: [float(x) * METRES_PER_CM for x in v]  # noqa: E731
    return {
        "format": FORMAT,
        "model_fingerprint": bytes(fingerprint).hex(),
        "header": {"magic": HEADER_MAGIC.decode("ascii"), "fixed_size": HEADER_FIXED_SIZE,
                   "fields": {t.name.lower(): int(t) for t in FieldType}},
        "frame": describe_layout(),
        "synthesis": synthesizer.describe(),
        "residual": {"flag": FLAG_RESIDUAL, **describe_layouts(),
                     "basis": None if synthesizer.model.residual is None else synthesizer.model.residual.json_object()},
        "interpretation": FapInterpreter(rig).describe(),
        "pieces": [p.as_json() for p in pieces(rig)],
        "pose": {"node": "head", "pivot": cm(model.head_centre), "degrees": True,
                 "rotation": "R = Ry(yaw) Rx(pitch) Rz(roll) (protocol.pose_convention), Euler order YXZ"},
        "camera": {"eye": cm(camera["eye"].default), "target": cm(camera["target"].default),
                   "fov_y_deg": camera["fov_y_deg"].default},
        "units": "m",
        "fapu_cm": {k: float(v) for k, v in model.fapu.items()},
    }


class _Blob:
    """The GLB's binary chunk: buffer views appended 4-byte aligned."""

    def __init__(self, gltf: gl.GLTF2):
        self.gltf, self.data = gltf, bytearray()

    def view(self, array: np.ndarray, target: int | None = None) -> int:
        raw = np.ascontiguousarray(array).tobytes()
        self.data += b"\0" * (-len(self.data) % 4)
        self.gltf.bufferViews.append(gl.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw),
                                                   target=target))
        self.data += raw
        return len(self.gltf.bufferViews) - 1

    def accessor(self, array: np.ndarray, kind: str, target: int | None = None, bounds: bool = False) -> int:
        component = gl.UNSIGNED_INT if array.dtype == np.uint32 else gl.FLOAT
        a = gl.Accessor(bufferView=self.view(array, target), componentType=component, count=len(array), type=kind)
        if bounds:
            a.min, a.max = array.min(axis=0).tolist(), array.max(axis=0).tolist()
        self.gltf.accessors.append(a)
        return len(self.gltf.accessors) - 1

    def sparse(self, delta: np.ndarray, rows: np.ndarray, bounds: bool) -> int:
        """A VEC3 float accessor of len(delta) rows, zero except at ``rows`` (sorted)."""
        indices = self.view(rows.astype(np.uint32))
        values = self.view(delta[rows].astype(np.float32))
        a = gl.Accessor(componentType=gl.FLOAT, count=len(delta), type=gl.VEC3, byteOffset=None, sparse=gl.Sparse(
            count=len(rows), indices=gl.AccessorSparseIndices(bufferView=indices, componentType=gl.UNSIGNED_INT),
            values=gl.AccessorSparseValues(bufferView=values)))
        if bounds:  # glTF wants min/max of a POSITION accessor: of the values as stored (float32, zeros included)
            stored = np.zeros(delta.shape, np.float32)
            stored[rows] = delta[rows]
            a.min, a.max = stored.min(axis=0).tolist(), stored.max(axis=0).tolist()
        self.gltf.accessors.append(a)
        return len(self.gltf.accessors) - 1


def _targets(model: FaceModel, rig: FaceRig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per piece: position deltas (K, n, 3) cm at weight 1, normal deltas (K, n, 3), neutral normals (n, 3)."""
    normals = NormalEstimator(model.faces, model.n_vertices)
    neutral = model.vertices.astype(np.float64)
    base_n = normals(neutral).astype(np.float64)
    scale = np.array([p.scale for p in pieces(rig)])
    dense = (rig.B.toarray() * scale[None]).T.reshape(len(scale), model.n_vertices, 3)
    dn = np.stack([normals(neutral + d).astype(np.float64) - base_n for d in dense])
    return dense, dn, base_n


def _mesh(blob: _Blob, part: Part, model: FaceModel, deltas, normal_deltas, base_normals, names) -> int:
    """One part's mesh: its triangles, attributes and the morph targets that move it."""
    idx = part.vertices
    local = np.full(model.n_vertices, -1)
    local[idx] = np.arange(len(idx))
    tri = local[model.faces]
    tri = tri[(tri >= 0).all(axis=1)].astype(np.uint32)
    pos = ((model.vertices[idx] - part.pivot) * METRES_PER_CM).astype(np.float32)
    attributes = gl.Attributes(
        POSITION=blob.accessor(pos, gl.VEC3, gl.ARRAY_BUFFER, bounds=True),
        NORMAL=blob.accessor(base_normals[idx].astype(np.float32), gl.VEC3, gl.ARRAY_BUFFER),
        COLOR_0=blob.accessor(model.colors[idx, :3].astype(np.float32), gl.VEC3, gl.ARRAY_BUFFER))
    attributes._SPECULAR = blob.accessor(model.colors[idx, 3].astype(np.float32), gl.SCALAR, gl.ARRAY_BUFFER)
    targets, target_names = [], []
    for k, name in enumerate(names):
        d, dn = deltas[k][idx] * METRES_PER_CM, normal_deltas[k][idx]
        moved = np.flatnonzero(np.abs(d).max(axis=1) > 0)
        if not len(moved):
            continue
        turned = np.flatnonzero((np.abs(d).max(axis=1) > 0) | (np.abs(dn).max(axis=1) > _NORMAL_EPS))
        targets.append(gl.Attributes(POSITION=blob.sparse(d, moved, bounds=True), NORMAL=blob.sparse(dn, turned, False)))
        target_names.append(name)
    primitive = gl.Primitive(attributes=attributes, indices=blob.accessor(tri.ravel(), gl.SCALAR, gl.ELEMENT_ARRAY_BUFFER),
                             material=0, targets=targets or None)
    mesh = gl.Mesh(name=part.name, primitives=[primitive], weights=[0.0] * len(targets) or None,
                   extras={"targetNames": target_names} if target_names else None)
    blob.gltf.meshes.append(mesh)
    return len(blob.gltf.meshes) - 1


def _nodes(gltf: gl.GLTF2, model: FaceModel, part_meshes: list[tuple[Part, int]], camera: dict) -> None:
    """root > head (at the pose pivot) > face (back at the origin) > eyes, jaw (at their pivots); the camera."""
    c = (model.head_centre * METRES_PER_CM).tolist()
    gltf.nodes = [gl.Node(name="ninebyte_avatar", children=[1, 2]),
                  gl.Node(name="camera", camera=0, translation=camera["eye"]),
                  gl.Node(name="head", translation=c, children=[3])]
    index = {"head": 2}
    for part, mesh in part_meshes:
        index[part.name] = len(gltf.nodes)
        parent = gltf.nodes[index[part.parent]]
        parent.children = [*parent.children, index[part.name]]
        where = [-x for x in c] if part.name == "face" else (part.pivot * METRES_PER_CM).tolist()
        gltf.nodes.append(gl.Node(name=part.name, mesh=mesh, translation=where))
    gltf.nodes[2].children = [index["face"]]


def build_glb(model: FaceModel, rig: FaceRig, synthesizer, fingerprint: bytes) -> bytes:
    """The avatar as GLB bytes (see the module docstring)."""
    description = receiver_description(model, rig, synthesizer, fingerprint)
    gltf = gl.GLTF2(asset=gl.Asset(generator="ninebyte synthesizer (pygltflib)", version="2.0"))
    gltf.materials = [gl.Material(name="skin", doubleSided=True, pbrMetallicRoughness=gl.PbrMetallicRoughness(
        baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=0.55))]
    cam = description["camera"]
    gltf.cameras = [gl.Camera(type="perspective", name="synthesizer camera", perspective=gl.Perspective(
        yfov=float(np.radians(cam["fov_y_deg"])), aspectRatio=4 / 3, znear=0.01, zfar=2.0))]
    blob = _Blob(gltf)
    deltas, normal_deltas, base_normals = _targets(model, rig)
    names = [p["target"] for p in description["pieces"]]
    part_meshes = [(part, _mesh(blob, part, model, deltas, normal_deltas, base_normals, names))
                   for part in parts(model, rig)]
    _nodes(gltf, model, part_meshes, cam)
    gltf.scenes = [gl.Scene(name="ninebyte avatar", nodes=[0], extras={"ninebyte": description})]
    gltf.scene = 0
    gltf.buffers = [gl.Buffer(byteLength=len(blob.data))]
    gltf.set_binary_blob(bytes(blob.data))
    return b"".join(gltf.save_to_bytes())


def default_glb() -> bytes:
    """The avatar of this synthesizer's own face model, deformation and expression model."""
    from .default_model import default_fingerprint
    from .pipeline import FaceAnimator
    animator = FaceAnimator()
    return build_glb(animator.face, animator.rig, animator.synthesizer, default_fingerprint())


def read_description(glb: bytes) -> dict:
    """``extras.ninebyte`` of a GLB this module wrote (for tests and tools)."""
    gltf = gl.GLTF2.load_from_bytes(glb)
    return json.loads(json.dumps(gltf.scenes[0].extras))["ninebyte"]
