"""Checking the number arrays a model file holds: one helper for every part that reads them."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np


def finite_array(a, shape: tuple[int, ...], what: str, error: type[ValueError]) -> np.ndarray:
    """`a` as a read-only float64 array of `shape` with every value finite, else `error` naming `what`."""
    a = np.asarray(a, dtype=np.float64)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise error(f"{what} must be {shape} finite numbers, got shape {a.shape}")
    a.setflags(write=False)
    return a


def keyed_vector(values: Mapping[str, object], keys: Sequence[str], what: str, registry: str) -> np.ndarray:
    """Quantities keyed by `keys` -> (len(keys),) floats in that order; absent, None or not finite ->
    NaN (unobserved).  ValueError for a key not in `keys` (`what`, defined in `registry`) or a value
    that is no number."""
    unknown = set(values) - set(keys)
    if unknown:
        raise ValueError(f"unknown {what} key(s) {sorted(unknown)}; expected keys of {registry}")
    out = np.full(len(keys), np.nan)
    for j, k in enumerate(keys):
        v = values.get(k)
        if v is not None:
            try:
                fv = float(v)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise ValueError(f"{what} {k}: not a number: {v!r}") from None
            out[j] = fv if math.isfinite(fv) else np.nan
    return out
