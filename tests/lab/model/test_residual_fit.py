"""Fitting the residual basis: it finds the motion the expression model misses, and what it learns
brings a held-out face back through the shipped encoder and decoder."""

from __future__ import annotations

import numpy as np

from lab.model.residual import CORRECTED, ClipData, fit_basis, score
from protocol.frame import Frame
from protocol.model import FapSynthesizer, load_default_model

MODEL = load_default_model().replace(residual=None)
SYNTH = FapSynthesizer(MODEL)


def planted_clip(name: str, seed: int, n: int = 120) -> tuple[ClipData, np.ndarray]:
    """Frames of a face whose brows rise and fall together (the one pattern the model misses), on top
    of whatever the expression model rebuilds from its probabilities, with a little noise."""
    rng = np.random.default_rng(seed)
    pattern = np.array([1.0 if n in (31, 32, 35, 36) else 0.0 for n in CORRECTED]) * 120.0
    frames, measured = [], []
    for t in range(n):
        p = rng.dirichlet(np.ones(6))
        frame = Frame(tuple(p), 0.0, 0.0, 0.0)
        decoded = Frame(tuple(np.frombuffer(frame.encode()[:6], np.uint8) / 255.0), 0.0, 0.0, 0.0)
        rebuilt = SYNTH.fap_values(np.asarray(decoded.probabilities))
        lift = np.sin(t / 9.0 + seed)
        faps = {f: rebuilt.get(f, 0.0) + lift * pattern[i] + rng.normal(0, 3.0) for i, f in enumerate(CORRECTED)}
        faps.update({3: 100.0 * (t % 20), 19: 0.0, 20: 0.0, 23: 0.0, 24: 0.0, 25: 0.0, 26: 0.0})
        frames.append(decoded)
        measured.append(faps)
    return ClipData(name, measured, frames), pattern


def test_the_fit_finds_the_planted_motion_and_it_carries_to_a_held_out_clip():
    clips = [planted_clip(f"c{i}", i)[0] for i in range(3)]
    basis = fit_basis(clips, SYNTH)
    _, pattern = planted_clip("x", 0)
    leading = basis.scale * basis.components[:, 0]
    cos = abs(leading @ pattern) / (np.linalg.norm(leading) * np.linalg.norm(pattern))
    assert cos > 0.95
    held_out, _ = planted_clip("held", 7)
    layered = score(held_out, FapSynthesizer(MODEL.replace(residual=basis)))
    nine = score(held_out, SYNTH, layered=False)
    brows = {s.fap: s.r for s in layered.scores if s.fap in (31, 32, 35, 36)}
    assert min(brows.values()) > 0.95
    assert all(s.r < 0.5 for s in nine.scores if s.fap in brows)  # the 9 bytes alone do not follow them
    assert {s.fap: s.r for s in layered.scores}[3] > 0.99  # the jaw channel is exact to its step
