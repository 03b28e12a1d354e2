"""This system as a "coder", next to the MPEG-4 baselines: 9 bytes a frame, zero delay.

The analysis end runs the DBN on the measured FAPs and sends the six probabilities
(and the pose) in a 9-byte frame; the synthesis end decodes the frame and
reconstructs every FAP amplitude from the probabilities (static BN + Eq. 11).

Fidelity (the paper's Fig. 23) compares what the analysis DBN says about the
original measured FAPs with what the same DBN says about the FAPs the synthesis end
reconstructed.  The same measure applies to the MPEG-4 baselines (the DBN on their
decoded FAPs), so one table can hold them all.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from protocol.facs import MEASURED_KEYS, MEASURES
from protocol.vocabulary import EXPRESSIONS


class ModelUnavailable(RuntimeError):
    """The expression model (protocol.model) could not be loaded; the message says why."""


@functools.lru_cache(maxsize=1)
def load_model():
    try:
        from protocol.model import load_default_model
    except ImportError as exc:
        raise ModelUnavailable(f"protocol.model has no load_default_model ({exc})") from None
    try:
        return load_default_model()
    except Exception as exc:  # a missing or malformed model file: say so, don't crash the report
        raise ModelUnavailable(f"load_default_model() failed: {type(exc).__name__}: {exc}") from None


def _filter_class():
    try:
        from protocol.model import ExpressionFilter
    except ImportError as exc:
        raise ModelUnavailable(f"protocol.model has no ExpressionFilter ({exc})") from None
    return ExpressionFilter


def _synthesizer_class():
    try:
        from protocol.model import FapSynthesizer
    except ImportError as exc:
        raise ModelUnavailable(f"protocol.model has no FapSynthesizer ({exc})") from None
    return FapSynthesizer


def filter_probabilities(rows: Iterable[Mapping[str, float | None] | None], model=None,
                         fps: float | None = None) -> np.ndarray:
    """(frames, 6): the analysis DBN run from scratch over per-frame measure dicts (None = no face);
    ``fps``: the clip's frame rate (frame t at t / fps s, as the analyzer times a file), None:
    the model's nominal frame interval."""
    model = model if model is not None else load_model()
    dbn = _filter_class()(model)
    out = [np.asarray(dbn.update(None if r is None else dict(r), None if fps is None else t / fps), dtype=float)
           for t, r in enumerate(rows)]
    return np.array(out).reshape(-1, len(EXPRESSIONS))


_SYNTHESIZERS: dict[int, object] = {}


def _synthesizer(model):
    # keyed by identity: the model object may not be hashable, and there is one per run
    if id(model) not in _SYNTHESIZERS:
        _SYNTHESIZERS[id(model)] = (_synthesizer_class()(model), model)
    return _SYNTHESIZERS[id(model)][0]


def synthesized_measures(p: Sequence[float], model=None) -> dict[str, float]:
    """The synthesis end's reconstructed FAPs (FAPU) as the analysis DBN's measure values.

    The signed MPEG-4 FAP values (amp(k) - amp(k_)) are turned into measures the way
    the analyzer measures them: k = value, k_ = -value, so what goes back into the DBN
    is a face the synthesizer could show, not two contradicting amplitudes.
    """
    model = model if model is not None else load_model()
    faps = _synthesizer(model).fap_values(np.asarray(p, dtype=float))
    out = {}
    for k in MEASURED_KEYS:
        m = MEASURES[k]
        if m.fap in faps:
            out[k] = -float(faps[m.fap]) if m.opposite else float(faps[m.fap])
    return out


def synthesized_fap_intensities(p: Sequence[float], model=None) -> dict[str, float]:
    """P(FAP = true | p) per FAP node (measure key, cheeks 41/42 included): the reconstructed
    FAP intensity scale of Figs. 16 and 21."""
    model = model if model is not None else load_model()
    synth = _synthesizer(model)
    values = synth.probabilities(np.asarray(p, dtype=float))
    return {str(k): float(v) for k, v in zip(synth.measure_keys, values)}


def nine_byte_round_trip(p: np.ndarray, pose_deg: np.ndarray) -> tuple[np.ndarray, int]:
    """Send every frame through the real 9-byte codec; (decoded probabilities, total bytes)."""
    from protocol.frame import decode_frame, encode_frame

    decoded = np.empty_like(p)
    total = 0
    for t, (probs, pose) in enumerate(zip(p, pose_deg)):
        yaw, pitch, roll = (0.0 if not np.isfinite(a) else float(a) for a in pose)
        data = encode_frame(tuple(float(x) for x in probs), yaw, pitch, roll)
        total += len(data)
        decoded[t] = decode_frame(data).probabilities
    return decoded, total


@dataclass(frozen=True)
class Fidelity:
    correlation: float  # Pearson over all frames x six probabilities
    mad: float  # mean absolute difference of the probabilities
    max_abs: float  # largest absolute difference of any probability in any frame


def fidelity(original: np.ndarray, other: np.ndarray) -> Fidelity:
    a, b = np.asarray(original, float).ravel(), np.asarray(other, float).ravel()
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    if len(a) < 2:
        return Fidelity(float("nan"), float("nan"), float("nan"))
    corr = float(np.corrcoef(a, b)[0, 1]) if a.std() > 1e-12 and b.std() > 1e-12 else float("nan")
    diff = np.abs(a - b)
    return Fidelity(corr, float(diff.mean()), float(diff.max()))


def nine_byte_fidelity(p_analysis: np.ndarray, pose_deg: np.ndarray, model=None,
                       fps: float | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """(probabilities the synthesis end received, the DBN's probabilities on its reconstructed FAPs,
    total bytes sent)."""
    received, total = nine_byte_round_trip(p_analysis, pose_deg)
    rows = [synthesized_measures(p, model) for p in received]
    return received, filter_probabilities(rows, model, fps), total
