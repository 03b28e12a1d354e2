"""PCA intraframe FAP coding (Tao et al.; Ahlberg & Li): each frame's FAP vector is sent as
its first k principal-component coefficients, each quantized to b bits.

The basis, the mean and each coefficient's range are learned on training clips
(leave-one-clip-out in the experiments) and are known to both ends; a frame costs
``ceil((1 + k*b) / 8)`` bytes: one presence bit plus the coefficients, byte-aligned.
FAPs missing in a frame the tracker did see are replaced by the training mean
before projection (PCA has no way to say "missing").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lab.evaluation.coding import CodingResult


@dataclass(frozen=True)
class PcaBasis:
    mean: np.ndarray  # (n_faps,)
    components: np.ndarray  # (k, n_faps), orthonormal rows
    low: np.ndarray  # (k,) training minimum of each coefficient
    high: np.ndarray  # (k,) training maximum

    @classmethod
    def fit(cls, training: np.ndarray, k: int) -> "PcaBasis":
        """Learn from a (frames, n_faps) array; rows with any NaN are skipped."""
        rows = training[np.isfinite(training).all(axis=1)]
        if len(rows) < 2:
            raise ValueError("PCA needs at least two complete training frames")
        k = min(k, rows.shape[1])
        mean = rows.mean(axis=0)
        _, _, vt = np.linalg.svd(rows - mean, full_matrices=False)
        components = vt[:k]
        coeffs = (rows - mean) @ components.T
        return cls(mean, components, coeffs.min(axis=0), coeffs.max(axis=0))

    @property
    def k(self) -> int:
        return int(self.components.shape[0])


def _levels(bits: int) -> int:
    if not 1 <= bits <= 16:
        raise ValueError("bits must be in 1..16")
    return (1 << bits) - 1


def encode_frame(basis: PcaBasis, values: np.ndarray, bits: int) -> np.ndarray | None:
    """Integer codes (k,) in 0..2**bits-1, or None when the frame has no FAP at all."""
    values = np.asarray(values, dtype=float)
    if not np.isfinite(values).any():
        return None
    filled = np.where(np.isfinite(values), values, basis.mean)
    c = (filled - basis.mean) @ basis.components.T
    span = np.maximum(basis.high - basis.low, 1e-12)
    return np.rint(np.clip((c - basis.low) / span, 0.0, 1.0) * _levels(bits)).astype(int)


def decode_frame(basis: PcaBasis, codes: np.ndarray | None, bits: int) -> np.ndarray:
    if codes is None:
        return np.full(basis.mean.shape, np.nan)
    span = basis.high - basis.low
    c = basis.low + np.asarray(codes, dtype=float) / _levels(bits) * span
    return basis.mean + c @ basis.components


def frame_bytes(k: int, bits: int) -> int:
    return math.ceil((1 + k * bits) / 8)


def code(sequence: np.ndarray, basis: PcaBasis, bits: int = 8) -> CodingResult:
    decoded = np.array([decode_frame(basis, encode_frame(basis, row, bits), bits) for row in sequence])
    decoded = decoded.reshape(sequence.shape)
    size = frame_bytes(basis.k, bits)
    return CodingResult(f"PCA intraframe (k={basis.k}, {bits} bits)", decoded,
                        (size,) * len(sequence), 0)
