"""The two special functions the model needs at run time, from numpy and the standard library.

Why not scipy.special: importing it costs about 0.3 s and 26 MB of memory in a process that
loads the model and nothing else of scipy's — the analyzer, the synthesizer's server process —
for two functions that numpy and `math` give exactly (scipy stays for the render workers'
sparse deformation and the lab's fitting).
"""

from __future__ import annotations

import math

import numpy as np

_ERFC = np.vectorize(math.erfc, otypes=[np.float64])


def log_softmax(z: np.ndarray, axis: int = -1) -> np.ndarray:
    """log(exp(z) / sum(exp(z))) along ``axis``, shifted by the largest value so nothing overflows."""
    z = np.asarray(z, dtype=np.float64)
    top = np.max(z, axis=axis, keepdims=True)
    shifted = z - np.where(np.isfinite(top), top, 0.0)
    return shifted - np.log(np.sum(np.exp(shifted), axis=axis, keepdims=True))


def normal_cdf(z: np.ndarray) -> np.ndarray:
    """P(Z < z) for a standard normal Z: erfc(-z / sqrt 2) / 2, accurate in both tails."""
    return 0.5 * _ERFC(-np.asarray(z, dtype=np.float64) / math.sqrt(2.0))
