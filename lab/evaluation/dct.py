"""MPEG-4 FBA DCT-mode FAP coding: a DCT-II over each FAP's values in 16-frame segments.

Per segment and FAP: per-frame presence flags (adaptive binary models), the gaps
filled by holding the nearest present value (so the transform sees a smooth curve);
then the orthonormal DCT-II of the 16 values, every coefficient quantized with the
FAP's step ``FAPS[n].quant_step * Q``.  The DC coefficient is predicted from the
previous segment's DC (as the standard does); AC coefficients are coded directly.
All through the same adaptive arithmetic coder, one terminated codeword per segment.

Because the transform is orthonormal, a per-coefficient error of at most step/2 gives
a per-frame RMS error of at most step/2 within a segment.  The price is delay: the
first frame of a segment cannot be sent before the segment's last frame is captured.
"""

from __future__ import annotations

import numpy as np
from scipy.fft import dct, idct

from lab.evaluation.arithmetic import (
    AdaptiveModel,
    ArithmeticDecoder,
    ArithmeticEncoder,
    SignedIntegerCoder,
)
from lab.evaluation.coding import CodingResult
from lab.evaluation.fap_sequence import QUANT_STEPS

SEGMENT = 16
# AC coefficients grouped by frequency band, one adaptive model per band and FAP:
# high bands are almost always zero, and a model of their own learns that at once.
_BANDS = ((1, 4), (4, 8), (8, SEGMENT))


def _band(k: int) -> int:
    return next(i for i, (a, b) in enumerate(_BANDS) if a <= k < b)


def _fill(column: np.ndarray) -> np.ndarray:
    """Hold the nearest earlier present value (the first present one before it)."""
    present = np.isfinite(column)
    if not present.any():
        return column
    idx = np.where(present, np.arange(len(column)), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = np.argmax(present)
    return column[idx]


class _DctState:
    def __init__(self, n_faps: int, segment: int) -> None:
        self.presence = [AdaptiveModel(2) for _ in range(n_faps)]
        self.dc = [SignedIntegerCoder(radius=15) for _ in range(n_faps)]
        self.ac = [[SignedIntegerCoder(radius=7) for _ in _BANDS] for _ in range(n_faps)]
        self.previous_dc = [0] * n_faps
        self.segment = segment


def _steps(q_scale: int, n_faps: int) -> np.ndarray:
    if not 1 <= q_scale <= 31:
        raise ValueError("q_scale must be in 1..31 (MPEG-4 fap_quant range)")
    return QUANT_STEPS[:n_faps] * q_scale


def encode_segment(state: _DctState, block: np.ndarray, steps: np.ndarray) -> bytes:
    """One (segment, n_faps) block (NaN = missing) -> one codeword."""
    enc = ArithmeticEncoder()
    for j in range(block.shape[1]):
        column = block[:, j]
        present = np.isfinite(column)
        for p in present:
            enc.encode(state.presence[j], int(p))
        if not present.any():
            continue
        q = np.rint(dct(_fill(column), type=2, norm="ortho") / steps[j]).astype(int)
        state.dc[j].encode(enc, q[0] - state.previous_dc[j])
        state.previous_dc[j] = int(q[0])
        for k in range(1, state.segment):
            state.ac[j][_band(k)].encode(enc, q[k])
    return enc.finish()


def decode_segment(state: _DctState, data: bytes, n_faps: int, steps: np.ndarray) -> np.ndarray:
    dec = ArithmeticDecoder(data)
    out = np.full((state.segment, n_faps), np.nan)
    for j in range(n_faps):
        present = np.array([dec.decode(state.presence[j]) for _ in range(state.segment)], dtype=bool)
        if not present.any():
            continue
        q = np.zeros(state.segment)
        q[0] = state.previous_dc[j] + state.dc[j].decode(dec)
        state.previous_dc[j] = int(q[0])
        for k in range(1, state.segment):
            q[k] = state.ac[j][_band(k)].decode(dec)
        values = idct(q * steps[j], type=2, norm="ortho")
        out[present, j] = values[present]
    return out


def code(sequence: np.ndarray, q_scale: int = 1, segment: int = SEGMENT) -> CodingResult:
    """Encode and decode a clip in segments; a short last segment is padded with its last frame
    (marked missing, so the padding costs presence flags but is never output)."""
    n_frames, n_faps = sequence.shape
    steps = _steps(q_scale, n_faps)
    enc_state, dec_state = _DctState(n_faps, segment), _DctState(n_faps, segment)
    packets: list[bytes] = []
    decoded = np.full((n_frames, n_faps), np.nan)
    for start in range(0, n_frames, segment):
        block = np.full((segment, n_faps), np.nan)
        chunk = sequence[start:start + segment]
        block[: len(chunk)] = chunk
        data = encode_segment(enc_state, block, steps)
        packets.append(data)
        decoded[start:start + len(chunk)] = decode_segment(dec_state, data, n_faps, steps)[: len(chunk)]
    return CodingResult(f"MPEG-4 DCT, {segment}-frame segments (Q={q_scale})", decoded,
                        tuple(len(p) for p in packets), segment - 1)
