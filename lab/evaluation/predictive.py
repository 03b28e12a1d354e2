"""MPEG-4 FBA "predictive" FAP coding: quantize, predict from the previous decoded value,
code the residual with an adaptive arithmetic coder.

Per FAP n the quantization step is ``FAPS[n].quant_step * Q`` (Q plays the role of
MPEG-4's fap_quant scale, 1..31; larger Q = coarser).  Each frame carries, per FAP,
a presence flag (the standard's fap_mask, here coded with an adaptive binary model
so an always-present FAP costs almost nothing) and, if present, the quantized value:
intra (absolute) the first time the FAP appears, afterwards the difference from the
previous decoded quantized value.  Quantizing the value and predicting from the
decoded one keeps encoder and decoder in lock-step (no drift).

Two packetisations are counted:
* ``per_frame=True``: each frame is its own terminated, byte-aligned codeword (what an
  interactive stream sends - a frame decodable as soon as it arrives, delay 0); the
  adaptive models carry over from frame to frame.
* ``per_frame=False``: one codeword for the whole clip (a lower bound on the bytes;
  not decodable frame by frame until the stream is flushed).
Counted bytes are the arithmetic codewords only: no start codes, no object/plane
headers, no transport headers (the 9-byte frame has none either).
"""

from __future__ import annotations

import numpy as np

from lab.evaluation.arithmetic import (
    AdaptiveModel,
    ArithmeticDecoder,
    ArithmeticEncoder,
    SignedIntegerCoder,
)
from lab.evaluation.coding import CodingResult
from lab.evaluation.fap_sequence import QUANT_STEPS


class _PredictiveState:
    """Models and predictor memory, identical on both ends."""

    def __init__(self, n_faps: int) -> None:
        self.presence = [AdaptiveModel(2) for _ in range(n_faps)]
        self.intra = [SignedIntegerCoder(radius=7) for _ in range(n_faps)]
        self.residual = [SignedIntegerCoder(radius=15) for _ in range(n_faps)]
        self.previous: list[int | None] = [None] * n_faps


def quantize(values: np.ndarray, steps: np.ndarray) -> np.ndarray:
    return np.rint(values / steps)


class PredictiveEncoder:
    def __init__(self, q_scale: int = 1, steps: np.ndarray = QUANT_STEPS) -> None:
        if not 1 <= q_scale <= 31:
            raise ValueError("q_scale must be in 1..31 (MPEG-4 fap_quant range)")
        self.steps = np.asarray(steps, dtype=float) * q_scale
        self._state = _PredictiveState(len(self.steps))

    def encode_frame(self, values: np.ndarray, encoder: ArithmeticEncoder) -> None:
        """Code one frame (len(steps) floats in FAPU, NaN = not present) into `encoder`."""
        st = self._state
        q = quantize(np.asarray(values, dtype=float), self.steps)
        for j, v in enumerate(q):
            present = bool(np.isfinite(v))
            encoder.encode(st.presence[j], int(present))
            if not present:
                continue
            v = int(v)
            if st.previous[j] is None:
                st.intra[j].encode(encoder, v)
            else:
                st.residual[j].encode(encoder, v - st.previous[j])
            st.previous[j] = v


class PredictiveDecoder:
    def __init__(self, q_scale: int = 1, steps: np.ndarray = QUANT_STEPS) -> None:
        self.steps = np.asarray(steps, dtype=float) * q_scale
        self._state = _PredictiveState(len(self.steps))

    def decode_frame(self, decoder: ArithmeticDecoder) -> np.ndarray:
        st = self._state
        out = np.full(len(self.steps), np.nan)
        for j in range(len(self.steps)):
            if not decoder.decode(st.presence[j]):
                continue
            if st.previous[j] is None:
                v = st.intra[j].decode(decoder)
            else:
                v = st.previous[j] + st.residual[j].decode(decoder)
            st.previous[j] = v
            out[j] = v * self.steps[j]
        return out


def encode_sequence(sequence: np.ndarray, q_scale: int = 1, per_frame: bool = True) -> list[bytes]:
    """Codewords for a (frames, n_faps) sequence: one per frame, or one for the clip."""
    enc = PredictiveEncoder(q_scale, QUANT_STEPS[: sequence.shape[1]])
    packets: list[bytes] = []
    stream = ArithmeticEncoder()
    for row in sequence:
        enc.encode_frame(row, stream)
        if per_frame:
            packets.append(stream.finish())
            stream = ArithmeticEncoder()
    if not per_frame:
        packets.append(stream.finish())
    return packets


def decode_sequence(packets: list[bytes], n_frames: int, n_faps: int, q_scale: int = 1,
                    per_frame: bool = True) -> np.ndarray:
    dec = PredictiveDecoder(q_scale, QUANT_STEPS[:n_faps])
    out = np.full((n_frames, n_faps), np.nan)
    stream = None if per_frame else ArithmeticDecoder(packets[0])
    for t in range(n_frames):
        out[t] = dec.decode_frame(ArithmeticDecoder(packets[t]) if per_frame else stream)
    return out


def code(sequence: np.ndarray, q_scale: int = 1, per_frame: bool = True) -> CodingResult:
    """Encode and decode a clip; the result holds the decoder's output and the real byte counts."""
    packets = encode_sequence(sequence, q_scale, per_frame)
    decoded = decode_sequence(packets, sequence.shape[0], sequence.shape[1], q_scale, per_frame)
    mode = "per-frame packets" if per_frame else "one stream"
    return CodingResult(f"MPEG-4 predictive + arithmetic (Q={q_scale}, {mode})", decoded,
                        tuple(len(p) for p in packets), 0)
