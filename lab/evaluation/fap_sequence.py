"""FAP sequences as arrays: what the MPEG-4 baselines code, and the way back to model measures.

A direct MPEG-4 transmission sends one signed value per FAP per frame.  The
analyzer measures 22 FAPs (Table III without the cheeks 41/42); the paper's
"opposite" quantities (5_, 31_, ...) are the same FAP with the other sign, so they
need no bits of their own.  A sequence is a (frames, 22) float array in FAPU with
NaN where the tracker gave nothing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from protocol.facs import MEASURED_KEYS, MEASURES
from protocol.vocabulary import FAPS

# The FAPs a direct transmission carries, in a fixed order.
CODED_FAPS: tuple[int, ...] = tuple(MEASURES[k].fap for k in MEASURED_KEYS if not MEASURES[k].opposite)
CODED_KEYS: tuple[str, ...] = tuple(str(n) for n in CODED_FAPS)
QUANT_STEPS: np.ndarray = np.array([FAPS[n].quant_step for n in CODED_FAPS], dtype=float)


def faps_from_measures(rows: Sequence[Mapping[str, float | None] | None]) -> np.ndarray:
    """(frames, len(CODED_FAPS)) float array from per-frame measure dicts (None = frame missing)."""
    out = np.full((len(rows), len(CODED_KEYS)), np.nan)
    for t, row in enumerate(rows):
        if row is None:
            continue
        for j, key in enumerate(CODED_KEYS):
            v = row.get(key)
            if v is not None and np.isfinite(v):
                out[t, j] = float(v)
    return out


def measures_from_faps(vector: np.ndarray) -> dict[str, float | None] | None:
    """Measure dict (incl. opposite variants) for one frame of FAP values; None if all missing."""
    vector = np.asarray(vector, dtype=float)
    if not np.isfinite(vector).any():
        return None
    out: dict[str, float | None] = {}
    for key in MEASURED_KEYS:
        m = MEASURES[key]
        v = vector[CODED_FAPS.index(m.fap)]
        out[key] = None if not np.isfinite(v) else (-float(v) if m.opposite else float(v))
    return out
