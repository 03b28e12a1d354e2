"""What every FAP coder reports: the decoded sequence, the bytes it cost and its delay."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CodingResult:
    """One clip through one coder.

    decoded: (frames, n_faps) float, FAPU, NaN where the decoder knows nothing was sent.
    packet_bytes: sizes of the byte strings the coder produced (one per frame for a
        per-frame packetised stream, one per segment for DCT, one for a single stream).
    delay_frames: frames the encoder must wait for beyond the current one before it can
        send the current frame's data (0 = interactive).
    """

    name: str
    decoded: np.ndarray
    packet_bytes: tuple[int, ...]
    delay_frames: int

    @property
    def n_frames(self) -> int:
        return int(self.decoded.shape[0])

    @property
    def total_bytes(self) -> int:
        return int(sum(self.packet_bytes))

    @property
    def bytes_per_frame(self) -> float:
        return self.total_bytes / max(1, self.n_frames)

    def kbit_per_s(self, fps: float = 30.0) -> float:
        return self.bytes_per_frame * 8.0 * fps / 1000.0


def rms_error(original: np.ndarray, decoded: np.ndarray) -> float:
    """Root-mean-square error in FAPU over the entries present in both (NaN-aware)."""
    both = np.isfinite(original) & np.isfinite(decoded)
    if not both.any():
        return float("nan")
    return float(np.sqrt(np.mean((original[both] - decoded[both]) ** 2)))
