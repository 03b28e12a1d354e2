"""The page's vertex normals (synthesizer/web/static/normals.js), run in node, against the
synthesizer's NormalEstimator on the same deformed face part."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from protocol.frame import decode_frame, encode_frame
from synthesizer.gltf_export import parts
from synthesizer.pipeline import FaceAnimator
from synthesizer.renderer import NormalEstimator
from synthesizer.web import files

NODE = shutil.which("node")


@pytest.mark.skipif(NODE is None, reason="node is not installed (make setup installs it)")
def test_the_page_computes_the_normals_the_synthesizer_does():
    animator = FaceAnimator()
    f = decode_frame(encode_frame([0.05, 0.02, 0.02, 0.02, 0.09, 0.8], 0, 0, 0))  # a surprised face: lips, jaw, brows
    posed = animator.pose(animator.fap_values(f.probabilities), 0, 0, 0)[0]
    face = parts(animator.face, animator.rig)[0]
    local = np.full(animator.face.n_vertices, -1)
    local[face.vertices] = np.arange(len(face.vertices))
    tri = local[animator.face.faces]
    tri = tri[(tri >= 0).all(axis=1)]  # the part's own triangles, as its glTF mesh has them
    positions = posed[face.vertices]
    expected = NormalEstimator(tri, len(positions))(positions)
    module = (files.STATIC_DIR / "normals.js").as_uri()
    program = (f"import {{ vertexNormals }} from '{module}';\n"
               "import { readFileSync } from 'node:fs';\n"
               "const input = JSON.parse(readFileSync(0, 'utf8'));\n"
               "const out = new Float32Array(input.positions.length);\n"
               "vertexNormals(Uint32Array.from(input.index), Float32Array.from(input.positions), out);\n"
               "process.stdout.write(JSON.stringify(Array.from(out)));\n")
    stdin = json.dumps({"index": tri.ravel().tolist(), "positions": positions.astype(np.float32).ravel().tolist()})
    run = subprocess.run([NODE, "--input-type=module", "-e", program], input=stdin, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    got = np.asarray(json.loads(run.stdout)).reshape(-1, 3)
    assert np.abs(got - expected).max() < 1e-5
    assert np.abs(np.linalg.norm(got, axis=1) - 1).max() < 1e-5  # every vertex of the part is on a triangle
