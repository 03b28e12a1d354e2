"""The tracker's canonical face mesh, read from ``face_landmarker.task``.

The zip holds ``geometry_pipeline_metadata_landmarks.binarypb``, a serialized
``mediapipe.GeometryPipelineMetadata`` protobuf.  mediapipe 1.2.3's wheel ships no
generated Python module for it, so this file carries a minimal protobuf wire
reader for the three fields we use (written by hand because pulling in the whole
``protobuf`` runtime plus a .proto compile step for ~20 kB of floats is heavier than
60 lines):

    GeometryPipelineMetadata { Mesh3d canonical_mesh = 1;
                               repeated WeightedLandmarkRef procrustes_landmark_basis = 2;
                               InputSource input_source = 3; }   // numbers as found in the file
    WeightedLandmarkRef      { uint32 landmark_id = 1; float weight = 2; }
    Mesh3d                   { VertexType vertex_type = 1; PrimitiveType primitive_type = 2;
                               repeated float vertex_buffer = 3;   // x, y, z, u, v per vertex
                               repeated uint32 index_buffer = 4; } // triangles
"""

from __future__ import annotations

import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MEMBER = "geometry_pipeline_metadata_landmarks.binarypb"


class MeshFormatError(ValueError):
    """The metadata file is not the protobuf we expect."""


@dataclass(frozen=True)
class CanonicalMesh:
    vertices: np.ndarray  # (468, 3) float64, the file's own axes (x to the image's right, y up, z toward the viewer), cm
    uv: np.ndarray  # (468, 2) float64
    triangles: np.ndarray  # (898, 3) int64
    procrustes: dict[int, float]  # landmark index -> weight


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if pos >= len(buf):
            raise MeshFormatError("truncated varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise MeshFormatError("varint too long")


def _fields(buf: bytes):
    """Yield (field number, wire type, value) where value is int (varint/fixed) or bytes (length-delimited)."""
    pos = 0
    while pos < len(buf):
        key, pos = _varint(buf, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _varint(buf, pos)
        elif wire == 1:
            if pos + 8 > len(buf):
                raise MeshFormatError("truncated fixed64")
            value, pos = buf[pos:pos + 8], pos + 8
        elif wire == 2:
            length, pos = _varint(buf, pos)
            if pos + length > len(buf):  # check the declared length before reading it
                raise MeshFormatError(f"field {number}: length {length} runs past the end")
            value, pos = buf[pos:pos + length], pos + length
        elif wire == 5:
            if pos + 4 > len(buf):
                raise MeshFormatError("truncated fixed32")
            value, pos = buf[pos:pos + 4], pos + 4
        else:
            raise MeshFormatError(f"unsupported wire type {wire}")
        yield number, wire, value


def _packed_varints(buf: bytes) -> list[int]:
    out, pos = [], 0
    while pos < len(buf):
        v, pos = _varint(buf, pos)
        out.append(v)
    return out


def parse_metadata(data: bytes) -> CanonicalMesh:
    floats: list[float] = []
    indices: list[int] = []
    procrustes: dict[int, float] = {}
    for number, wire, value in _fields(data):
        if number == 2 and wire == 2:
            lid, weight = 0, 0.0
            for n, w, v in _fields(value):
                if n == 1 and w == 0:
                    lid = v
                elif n == 2 and w == 5:
                    weight = struct.unpack("<f", v)[0]
            procrustes[lid] = weight
        elif number == 1 and wire == 2:
            for n, w, v in _fields(value):
                if n == 3 and w == 2:  # packed floats
                    floats.extend(struct.unpack(f"<{len(v) // 4}f", v))
                elif n == 3 and w == 5:  # unpacked float
                    floats.append(struct.unpack("<f", v)[0])
                elif n == 4 and w == 2:
                    indices.extend(_packed_varints(v))
                elif n == 4 and w == 0:
                    indices.append(v)
    if not floats or len(floats) % 5 or not indices or len(indices) % 3:
        raise MeshFormatError(f"{len(floats)} vertex floats / {len(indices)} indices: not x,y,z,u,v and triangles")
    vb = np.asarray(floats, dtype=np.float64).reshape(-1, 5)
    tri = np.asarray(indices, dtype=np.int64).reshape(-1, 3)
    if tri.max() >= len(vb):
        raise MeshFormatError("triangle index out of range")
    return CanonicalMesh(vb[:, :3].copy(), vb[:, 3:].copy(), tri, procrustes)


def load_canonical_mesh(task_path: Path | str | None = None) -> CanonicalMesh:
    if task_path is None:
        from protocol.assets import asset_path
        task_path = asset_path("face_landmarker.task")
    with zipfile.ZipFile(task_path) as zf:
        return parse_metadata(zf.read(MEMBER))
