"""A still whose face the landmarker does not find, read once more inside a border.

Why: the landmarker first looks for the face with a detector that expects some picture around
it, and on a tight crop (a face cut at the brows or the chin, as news photos and thumbnails
often are) it may find none.  The same photo padded by a quarter of its larger side, edge
pixels repeated (a border of plain colour would draw an edge the detector may take for an
outline), gives it that room: of the 195 wild_stills photos, 4 are missed as they are and 3 of
them are found padded, and every photo of tcce_dev, ckplus_dev and yalefaces is found either way
(`python -m lab.model.screening padding`).  On photos found both ways the padded landmarks lie
0.4-0.5% of the eye distance from the plain ones (median; 1.0% on wild_stills).

Only a still that was missed is read again, so every reading that found a face is unchanged
(the model learned from them stands), and a photo with no face costs two landmarker calls.
Stills only: in video the landmarker tracks from frame to frame and a second call would break
its timestamps; a frame without a face is said as such.
"""

from __future__ import annotations

import cv2
import numpy as np

from analyzer.landmarker_output import LandmarkerOutput

# The border on each side, as a share of the photo's larger side.
MARGIN = 0.25


def with_border(bgr: np.ndarray, margin: float = MARGIN) -> tuple[np.ndarray, int]:
    """The photo inside a border of `margin` of its larger side (edge pixels repeated), and the
    border's width in pixels."""
    border = max(1, int(round(margin * max(bgr.shape[:2]))))
    return cv2.copyMakeBorder(bgr, border, border, border, border, cv2.BORDER_REPLICATE), border


def without_border(output: LandmarkerOutput, size: tuple[int, int], border: int) -> LandmarkerOutput:
    """A reading of the bordered photo as a reading of the (W, H) photo itself: x, y back into
    its [0, 1], z scaled like its x.  The transformation matrix is the bordered photo's (its
    rotation is the head's; its translation is of the larger picture)."""
    w, h = size
    scale = np.array([w + 2 * border, h + 2 * border, w + 2 * border], dtype=np.float64)
    shift = np.array([border, border, 0.0])
    normalized = (output.normalized * scale - shift) / np.array([w, h, w], dtype=np.float64)
    return LandmarkerOutput(normalized, output.blendshapes, output.transform)
