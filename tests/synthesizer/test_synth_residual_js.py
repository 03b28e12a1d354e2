"""The browser's residual layer and FAP reading (synthesizer/web/static/residual.js) against the
Python ones, run in node on the avatar's own description."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from protocol.model.residual import apply_residual
from protocol.residual import Residual
from synthesizer.gltf_export import build_glb, read_description
from synthesizer.pipeline import FaceAnimator
from synthesizer.web import files

NODE = shutil.which("node")


@pytest.mark.skipif(NODE is None, reason="node is not installed (make setup installs it)")
def test_the_page_lays_the_residual_over_and_reads_faps_as_the_synthesizer_does(fingerprint):
    animator = FaceAnimator()
    # As the page gets it: through the GLB (whose extras drop empty lists, such as a component's FAPs).
    description = read_description(build_glb(animator.face, animator.rig, animator.synthesizer, fingerprint))
    rng = np.random.default_rng(5)
    cases, expected = [], []
    for i in range(12):
        p = rng.dirichlet(np.ones(6) * 0.4)
        rebuilt = animator.fap_values(p)
        values = [rng.uniform(-200, 1800), rng.uniform(-300, 1400), rng.uniform(-300, 1400),
                  rng.uniform(-40000, 40000), rng.uniform(-20000, 20000), rng.uniform(-4, 4), rng.uniform(-4, 4)]
        values = [None if rng.random() < 0.2 else v for v in values]
        residual = Residual.from_values(1, values)
        faps = apply_residual(rebuilt, residual, animator.synthesizer.model.residual)
        expected.append((faps, animator.interpret(faps)))
        cases.append({"rebuilt": list(rebuilt.items()), "codes": list(residual.codes), "layout": 1})
    module = (files.STATIC_DIR / "residual.js").as_uri()
    program = (f"import {{ applyResidual, interpret }} from '{module}';\n"
               "import { readFileSync } from 'node:fs';\n"
               "const input = JSON.parse(readFileSync(0, 'utf8'));\n"
               "const out = input.cases.map((c) => {\n"
               "  const faps = applyResidual(new Map(c.rebuilt), Uint8Array.from(c.codes), c.layout, input.residual);\n"
               "  return [[...faps], [...interpret(faps, input.interpretation)]];\n"
               "});\n"
               "process.stdout.write(JSON.stringify(out));\n")
    stdin = json.dumps({"cases": cases, "residual": description["residual"], "interpretation": description["interpretation"]})
    run = subprocess.run([NODE, "--input-type=module", "-e", program], input=stdin, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    for (faps_js, amps_js), (faps, amps) in zip(json.loads(run.stdout), expected):
        faps_js, amps_js = dict(faps_js), dict(amps_js)
        assert set(faps_js) == set(faps) and set(amps_js) == set(amps)
        assert all(abs(faps_js[n] - v) < 1e-6 for n, v in faps.items())
        assert all(abs(amps_js[n] - v) < 1e-6 for n, v in amps.items())

