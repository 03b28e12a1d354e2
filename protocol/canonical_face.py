"""The tracker's canonical 3D face: MediaPipe's generic neutral mesh, read from the .task bundle (both ends use it).

`face_landmarker.task` is a zip; its ``geometry_pipeline_metadata_landmarks.binarypb`` is a
``GeometryPipelineMetadata`` protobuf (mediapipe/modules/face_geometry/protos):

    canonical_mesh = 1 (Mesh3d: vertex_type = 1, primitive_type = 2,
                        vertex_buffer = 3 (float, x y z u v per vertex), index_buffer = 4 (uint32))
    procrustes_landmark_basis = 2 (repeated WeightedLandmarkRef: landmark_id = 1, weight = 2)
    input_source = 3

mediapipe 1.2.3 ships neither these .proto files nor the protobuf runtime, so this file
reads the wire format itself: varints, fixed32 and length-delimited fields, packed or not.
That is ~30 lines and keeps a 10 MB dependency out for one 19 kB message.

The mesh is in centimetres, x toward the face's left (image right for a frontal face),
y up, z forward (out of the face): the face frame of `protocol.vocabulary`.
"""

from __future__ import annotations

import struct
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

N_MESH = 468  # canonical mesh vertices; the landmarker adds 10 iris points (468-477)
N_LANDMARKS = 478
# Iris landmarks: 468 = face's right pupil centre (+4 ring points), 473 = left pupil centre (+4).
RIGHT_IRIS = range(468, 473)
LEFT_IRIS = range(473, 478)
# Eye contours whose mean stands in for the pupil on the generic face (it has no iris points).
_RIGHT_EYE_RING = (33, 133, 159, 145, 160, 144, 158, 153)
_LEFT_EYE_RING = (263, 362, 386, 374, 387, 373, 385, 380)
_IRIS_RADIUS_CM = 0.58  # half the 11.7 mm human iris diameter


class MeshFormatError(ValueError):
    """The .task bundle does not hold the geometry metadata this reader understands."""


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if i >= len(buf):
            raise MeshFormatError("truncated varint")
        byte = buf[i]
        i += 1
        result |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return result, i


def _fields(buf: bytes):
    """Yield (field number, wire type, value) of one protobuf message."""
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value, i = buf[i:i + 8], i + 8
        elif wire == 2:
            n, i = _varint(buf, i)
            if i + n > len(buf):
                raise MeshFormatError("length-delimited field runs past the message")
            value, i = buf[i:i + n], i + n
        elif wire == 5:
            value, i = buf[i:i + 4], i + 4
        else:
            raise MeshFormatError(f"unsupported wire type {wire}")
        yield number, wire, value


def _floats(wire: int, value) -> list[float]:
    if wire == 5:
        return [struct.unpack("<f", value)[0]]
    if wire == 2:  # packed
        return list(struct.unpack(f"<{len(value) // 4}f", value))
    raise MeshFormatError("float field with wire type %d" % wire)


def _uints(wire: int, value) -> list[int]:
    if wire == 0:
        return [value]
    out, i = [], 0
    while i < len(value):  # packed varints
        v, i = _varint(value, i)
        out.append(v)
    return out


@dataclass(frozen=True)
class CanonicalFace:
    """The generic neutral face.

    vertices: (478, 3) float64, cm, face frame; rows 468-477 are synthetic iris points
        (the centre of each eye's contour, and a ring of the iris radius around it).
    uvs: (468, 2) float64 texture coordinates of the mesh vertices.
    triangles: (898, 3) int32 vertex indices.
    procrustes_weights: (478,) float64, the landmarker's own weights for rigid fitting
        (zero for landmarks it does not use).
    """

    vertices: np.ndarray
    uvs: np.ndarray
    triangles: np.ndarray
    procrustes_weights: np.ndarray


def parse_geometry_metadata(blob: bytes) -> CanonicalFace:
    vertex_buffer: list[float] = []
    index_buffer: list[int] = []
    weights = np.zeros(N_LANDMARKS)
    for number, wire, value in _fields(blob):
        if number == 1 and wire == 2:
            for n2, w2, v2 in _fields(value):
                if n2 == 3:
                    vertex_buffer += _floats(w2, v2)
                elif n2 == 4:
                    index_buffer += _uints(w2, v2)
        elif number == 2 and wire == 2:
            landmark_id, weight = 0, 0.0
            for n2, w2, v2 in _fields(value):
                if n2 == 1:
                    landmark_id = v2
                elif n2 == 2:
                    weight = _floats(w2, v2)[0]
            weights[landmark_id] = weight
    if len(vertex_buffer) != N_MESH * 5 or len(index_buffer) % 3:
        raise MeshFormatError(f"expected {N_MESH} vertices of 5 floats, got {len(vertex_buffer)} floats")
    vb = np.asarray(vertex_buffer, dtype=np.float64).reshape(N_MESH, 5)
    vertices = np.zeros((N_LANDMARKS, 3))
    vertices[:N_MESH] = vb[:, :3]
    ring = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float) * _IRIS_RADIUS_CM
    for iris, contour in ((RIGHT_IRIS, _RIGHT_EYE_RING), (LEFT_IRIS, _LEFT_EYE_RING)):
        centre = vertices[list(contour)].mean(axis=0)
        vertices[list(iris)] = centre + ring
    return CanonicalFace(
        vertices=vertices,
        uvs=vb[:, 3:5].copy(),
        triangles=np.asarray(index_buffer, dtype=np.int32).reshape(-1, 3),
        procrustes_weights=weights,
    )


def load_canonical_face(task_path: str | Path | None = None) -> CanonicalFace:
    """The canonical face from the landmarker bundle (default: the project's asset)."""
    if task_path is None:
        from protocol.asset_dir import asset_path

        task_path = asset_path("face_landmarker.task")
    return _load(str(task_path))


@lru_cache(maxsize=4)
def _load(task_path: str) -> CanonicalFace:
    try:
        with zipfile.ZipFile(task_path) as zf:
            blob = zf.read("geometry_pipeline_metadata_landmarks.binarypb")
    except (KeyError, zipfile.BadZipFile) as exc:
        raise MeshFormatError(f"{task_path}: no geometry metadata ({exc})") from exc
    face = parse_geometry_metadata(blob)
    for a in (face.vertices, face.uvs, face.triangles, face.procrustes_weights):
        a.setflags(write=False)  # shared, cached: nobody may edit it in place
    return face
