"""The neutral face and its FAPUs (Table II).

A `NeutralFace` holds everything later frames are measured against:
* ``shape_model``: the 3D face shape model (3D-FSM) calibrated on this neutral face
  (`analyzer.pose.calibrate_shape`); the pose of every later frame is fitted to it.
* ``points``: the neutral face's pose-free feature points (face frame, model units),
  from which each measure's neutral value is taken.
* ``fapus``: the five distance units of Table II, each a neutral distance / 1024.

Three ways to get one: the median of a few neutral frames (`neutral_from_detections`,
the default: the first frames of the source), or the population average
(`generic_neutral`: MediaPipe's canonical face, for a lone still).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from protocol.canonical_face import load_canonical_face
from analyzer.pose import calibrate_shape, control_set, face_frame_points, to_up_frame
from analyzer.tracker import Detection
from analyzer.errors import NeutralError
from protocol.feature_points import landmark
from protocol.vocabulary import FAPU_POINTS, DegenerateFaceError
from protocol.vocabulary import fapus_from_points as table_ii


@dataclass(frozen=True)
class NeutralFace:
    """shape_model, points: (478, 3) float64 face frame, cm-like model units; fapus: name -> units."""

    shape_model: np.ndarray
    points: np.ndarray
    fapus: dict[str, float]
    description: str
    # The population-average face, not this person's: the model reads FAPs measured against it
    # with its generic FAP nodes (`protocol.model.structure`), learned for that measurement.
    generic: bool = False


def fapus_from_points(points: np.ndarray) -> dict[str, float]:
    """Table II (`protocol.vocabulary.fapus_from_points`) from pose-free neutral points (478, 3)."""
    try:
        return table_ii({name: points[landmark(name)] for name in FAPU_POINTS})
    except DegenerateFaceError as exc:
        raise NeutralError(f"neutral face gives {exc}: eyes closed or no face?") from exc


def generic_neutral() -> NeutralFace:
    """The population-average neutral face: MediaPipe's canonical mesh, uncalibrated.

    Its depths are the mesh's, while a frame's z comes from the landmarker (scaled like x);
    the two agree only roughly, so the z-axis measures (16, 17) carry an offset against
    the generic neutral that a neutral photo of the same person does not have.
    """
    canon = load_canonical_face().vertices
    points = np.array(canon)
    return NeutralFace(np.array(canon), points, fapus_from_points(points), "generic (canonical face)", generic=True)


def neutral_from_detections(detections: Sequence[Detection], description: str = "",
                            control: np.ndarray | None = None, weights: np.ndarray | None = None) -> NeutralFace:
    """A neutral face from one or more detections of the same (neutral, near-frontal) face.

    Each detection calibrates the generic model (x, y from the image, depth kept), and the
    median over detections is the shape model; the neutral points are then the median of
    each detection's pose-free points against that model.  The median resists a blink or
    a tracking glitch in one of the frames.  ``control``/``weights`` must be the set later
    frames are fitted with: the calibrated model inherits the pose the calibration saw
    (None: `control_set()`, the analyzer's default set, as `FrameMeasurer` has it).
    """
    if control is None:
        control, weights = control_set()
    if not detections:
        raise NeutralError(f"no face found in the neutral {description or 'frames'}")
    generic = load_canonical_face().vertices
    shapes = [calibrate_shape(to_up_frame(d.pixels), generic, control, weights) for d in detections]
    shape_model = np.median(np.stack(shapes), axis=0)
    points = np.median(np.stack([face_frame_points(d.pixels, shape_model, control, weights)[1]
                                 for d in detections]), axis=0)
    return NeutralFace(shape_model, points, fapus_from_points(points),
                       description or f"median of {len(detections)} frames")
