"""Checking the number arrays a model file holds: one helper for every part that reads them."""

from __future__ import annotations

import numpy as np


def finite_array(a, shape: tuple[int, ...], what: str, error: type[ValueError]) -> np.ndarray:
    """`a` as a read-only float64 array of `shape` with every value finite, else `error` naming `what`."""
    a = np.asarray(a, dtype=np.float64)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise error(f"{what} must be {shape} finite numbers, got shape {a.shape}")
    a.setflags(write=False)
    return a
