"""A still read twice: as it is and mirrored left to right, the two readings averaged.

Why: on a photo the landmarker's errors are its own for that image, and its mirror image is a
second, partly independent look at the same face (test-time augmentation).  Mapped back - x to
1 - x, each landmark to its mirror partner on the canonical mesh (`protocol.canonical_face`, whose
left and right halves are exact mirror images), each left blendshape to its right one - the two
readings are averaged.  Between the two readings of a tcce_dev or CK+ photo a FAP differs by a
fifth to two thirds of its spread over the set (the brow squeeze, FAP 37, the least alike: r 0.79
on CK+'s 128-pixel crops); averaging halves the variance of what the two do not share.

Opt-in (``--stills --mirror``), not the default: held out, it lifts CK+ (own neutral, LOSO 84.3 ->
86.9%) and every generic-neutral row, but lowers tcce_dev's own-neutral rows (LOSO 70.4 -> 69.3%,
CK+ -> tcce 54.7 -> 53.0%) and puts tcce_dev's calm photos at 0.351 against the generic face, and
the model was learned from photos read once (lab/model/README.md, "A still read twice";
``python -m lab.model.trials mirror``).  Only stills, their calm photos included: a video frame
has its neighbours (the filter in time), and a second landmarker call a frame would halve the
analyzer's frame rate.

The facial transformation matrix, when asked for, is the plain reading's: the pose is measured
from the averaged landmarks (`analyzer.pose`), and rotation matrices do not average.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from analyzer.landmarker_output import LandmarkerOutput
from analyzer.tracker import BLENDSHAPE_NAMES, FaceTracker, TrackerInput


@lru_cache(maxsize=1)
def landmark_partners() -> np.ndarray:
    """(478,) index of each landmark's mirror partner (itself on the midline), from the canonical mesh."""
    from protocol.canonical_face import load_canonical_face

    v = np.asarray(load_canonical_face().vertices, dtype=np.float64)[:, :3]
    mirrored = v * np.array([-1.0, 1.0, 1.0])
    gaps = np.linalg.norm(v[None, :, :] - mirrored[:, None, :], axis=2)
    partners = gaps.argmin(axis=1)
    if gaps[np.arange(len(v)), partners].max() > 1e-3 or not np.array_equal(partners[partners], np.arange(len(v))):
        raise ValueError("the canonical face is not left-right symmetric: no mirror partners")
    return partners


def _swapped_side(name: str) -> str:
    for a, b in (("Left", "Right"), ("Right", "Left")):
        if name.endswith(a):
            return name[:-len(a)] + b
    return name


BLENDSHAPE_PARTNERS = np.array([BLENDSHAPE_NAMES.index(_swapped_side(n)) for n in BLENDSHAPE_NAMES])


def unmirrored(output: LandmarkerOutput) -> LandmarkerOutput:
    """The landmarker's reading of a mirrored image, as a reading of the image itself."""
    normalized = output.normalized[landmark_partners()].copy()
    normalized[:, 0] = 1.0 - normalized[:, 0]  # pixel centres: column i <-> W - 1 - i
    shapes = None if output.blendshapes is None else output.blendshapes[BLENDSHAPE_PARTNERS]
    transform = None
    if output.transform is not None:  # canonical -> camera, both frames mirrored in x
        flip = np.diag([-1.0, 1.0, 1.0, 1.0])
        transform = flip @ output.transform @ flip
    return LandmarkerOutput(normalized, shapes, transform)


def averaged(plain: LandmarkerOutput | None, mirrored: LandmarkerOutput | None) -> LandmarkerOutput | None:
    """The mean of the two readings (`mirrored` already mapped back); either alone when the other found no face."""
    if plain is None or mirrored is None:
        return plain if mirrored is None else mirrored
    shapes = (None if plain.blendshapes is None or mirrored.blendshapes is None
              else ((plain.blendshapes + mirrored.blendshapes) / 2).astype(plain.blendshapes.dtype))
    return LandmarkerOutput((plain.normalized + mirrored.normalized) / 2, shapes, plain.transform)


@dataclass(frozen=True)
class MirroredInput:
    """A still and its mirror image, both ready for the landmarker."""

    plain: TrackerInput
    mirrored: TrackerInput

    @property
    def size(self) -> tuple[int, int]:
        return self.plain.size


class MirroringTracker:
    """A `FaceTracker` (IMAGE mode) for stills whose every reading is the mean of the image's and
    its mirror image's; the same surface (`prepare`, `landmark`, `detection`, `track`, `close`)."""

    def __init__(self, tracker: FaceTracker):
        if tracker.video:
            raise ValueError("mirrored readings are for stills (an IMAGE-mode tracker)")
        self.tracker = tracker
        self.video = False

    def prepare(self, bgr: np.ndarray) -> MirroredInput:
        return MirroredInput(self.tracker.prepare(bgr), self.tracker.prepare(cv2.flip(bgr, 1)))

    def landmark(self, prepared: MirroredInput, timestamp_s: float = 0.0) -> LandmarkerOutput | None:
        plain = self.tracker.landmark(prepared.plain, timestamp_s)
        mirrored = self.tracker.landmark(prepared.mirrored, timestamp_s)
        return averaged(plain, None if mirrored is None else unmirrored(mirrored))

    def close(self) -> None:
        self.tracker.close()

    # FaceTracker's own composition of the steps above, on this tracker's steps.
    detection = staticmethod(FaceTracker.detection)
    detect = FaceTracker.detect
    track = FaceTracker.track
    __enter__ = FaceTracker.__enter__
    __exit__ = FaceTracker.__exit__
