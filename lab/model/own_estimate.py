"""Learning `protocol.model.own_estimate.OwnFapEstimate`: a generic-measured still's FAPs as if
measured against the person's calm face, from its generic FAPs and the landmarker's blendshapes.

Learned on the photos that were measured both ways (each photo set's people with a calm photo):
ridge regression from a photo's generic FAPs and blendshape scores to the same photo's own FAPs.
The inputs are the blendshapes that FACS AUs of the model correspond to (`BLENDSHAPES`); the
gaze (eyeLook*), the jaw's and mouth's sideways shifts, cheekPuff and the landmarker's
"_neutral" score are left out: where a person looks and how a mouth is shifted is not what the
model reads.  Screened first with the regression (`python -m lab.model.screening blendshapes`);
the strength is the first value tried there, not selected on the held-out rows.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lab.model.data import FapTable
from protocol.model.own_estimate import OwnFapEstimate

STRENGTH = 10.0  # ridge penalty on the standardised inputs' weights
# ARKit / MediaPipe shape -> the FACS AU it corresponds to (all but 18, the lip pucker, are the model's AUs)
BLENDSHAPE_AUS = {
    "browInnerUp": 1, "browOuterUpLeft": 2, "browOuterUpRight": 2, "browDownLeft": 4, "browDownRight": 4,
    "eyeWideLeft": 5, "eyeWideRight": 5, "cheekSquintLeft": 6, "cheekSquintRight": 6,
    "eyeSquintLeft": 7, "eyeSquintRight": 7, "noseSneerLeft": 9, "noseSneerRight": 9,
    "mouthUpperUpLeft": 10, "mouthUpperUpRight": 10, "mouthSmileLeft": 12, "mouthSmileRight": 12,
    "mouthFrownLeft": 15, "mouthFrownRight": 15, "mouthLowerDownLeft": 16, "mouthLowerDownRight": 16,
    "mouthShrugLower": 17, "mouthStretchLeft": 20, "mouthStretchRight": 20, "mouthPucker": 18,
    "mouthPressLeft": 24, "mouthPressRight": 24, "jawOpen": 26, "eyeBlinkLeft": 43, "eyeBlinkRight": 43,
}
BLENDSHAPES = tuple(BLENDSHAPE_AUS)


def paired(own: FapTable, generic: FapTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(generic FAPs, blendshapes, own FAPs) of the photos in both tables (same person, same file)."""
    where = {(p, s): i for i, (p, s) in enumerate(zip(own.performers, own.sources))}
    pairs = [(j, where[key]) for j, key in enumerate(zip(generic.performers, generic.sources)) if key in where]
    g, o = np.array([j for j, _ in pairs], dtype=np.int64), np.array([i for _, i in pairs], dtype=np.int64)
    return generic.values[g], generic.blendshape_columns(BLENDSHAPES)[g], own.values[o]


def learn_own_estimate(own: FapTable, generic: FapTable, strength: float = STRENGTH) -> OwnFapEstimate | None:
    """The map learned on the photos measured both ways; None when the tables have no blendshapes."""
    g, shapes, o = paired(own, generic)
    if len(g) < 2 or np.isnan(shapes).all():
        return None
    return fit_own_estimate(g, shapes, o, BLENDSHAPES, strength,
                            doc=f"ridge regression (strength {strength:g}, standardised inputs) of {len(g)} photos' "
                                "FAPs against their person's calm photo on the same photos' generic-measured FAPs "
                                "and blendshape scores; error_sd: its residual spread on them (lab.model.own_estimate)")


def ridge(x: np.ndarray, y: np.ndarray, strength: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(mean, scale, weights, bias) of the ridge regression y ~ bias + ((x - mean) / scale) @ weights
    (penalty `strength` on the weights; an unobserved entry of x or y counts as its column's mean)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    mean, bias = _column_mean(x), _column_mean(y)
    x = np.where(np.isnan(x), mean, x)
    scale = x.std(axis=0)
    scale = np.where(scale > 1e-9, scale, 1.0)
    z = (x - mean) / scale
    weights = np.linalg.solve(z.T @ z + strength * np.eye(z.shape[1]), z.T @ (np.where(np.isnan(y), bias, y) - bias))
    return mean, scale, weights, bias


def fit_own_estimate(generic: np.ndarray, blendshapes: np.ndarray, own: np.ndarray,
                     names: Sequence[str], strength: float, doc: str = "") -> OwnFapEstimate:
    """Ridge regression (inputs standardised, penalty `strength` on the weights) from the same
    photos' generic FAPs and blendshape scores to their own-neutral FAPs (unobserved: the mean)."""
    x = np.hstack([np.asarray(generic, dtype=np.float64), np.asarray(blendshapes, dtype=np.float64)])
    y = np.asarray(own, dtype=np.float64)
    mean, scale, weights, bias = ridge(x, y, strength)
    # the error the run-time reading assumes: the residual spread on these photos (observed FAPs only;
    # 1 FAPU floor for a FAP never observed, whose estimate is never read)
    seen = ~np.isnan(y)
    fitted = bias + ((np.where(np.isnan(x), mean, x) - mean) / scale) @ weights
    residual = np.where(seen, y - fitted, 0.0)
    error_sd = np.maximum(np.sqrt((residual ** 2).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)), 1.0)
    # 7 significant digits: the model file stays readable, the estimate moves by < 1e-5 FAPU
    r = lambda a: np.array([float(f"{v:.7g}") for v in np.ravel(a)]).reshape(np.shape(a))  # noqa: E731
    return OwnFapEstimate(names, r(mean), r(scale), r(weights), r(bias), r(error_sd), doc)


def _column_mean(a: np.ndarray) -> np.ndarray:
    """Mean of each column's observed values; 0 for a column never observed (FAPs 41/42)."""
    seen = ~np.isnan(a)
    return np.where(seen, a, 0.0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)
