"""MPEG-4 feature points (groups 2, 3, 4, 5, 8, 9) and where they sit on the tracker's mesh.

The analyzer reads these landmarks from MediaPipe's 478-point face mesh; the
synthesizer finds the same points on its face model, which is built from the same
canonical mesh (indices < 468 are mesh vertices, 468-477 the iris points).  Left and
right are the face's own (MediaPipe's landmark 33 is the face's right eye's outer corner).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FeaturePoint:
    name: str  # "group.index" as in ISO/IEC 14496-2 Annex C
    description: str
    landmark: int  # MediaPipe FaceLandmarker index
    tracked: bool = True  # False: on the model, but the analyzer does not rely on it (cheeks, Sec. IV-A)


_POINTS = (
    # group 2: jaw, chin, inner lips
    FeaturePoint("2.1", "bottom of the chin", 152),
    FeaturePoint("2.2", "middle of the upper inner lip", 13),
    FeaturePoint("2.3", "middle of the lower inner lip", 14),
    FeaturePoint("2.4", "left corner of the inner lip contour", 308),
    FeaturePoint("2.5", "right corner of the inner lip contour", 78),
    FeaturePoint("2.6", "midpoint of 2.2 and 2.4, upper inner lip", 312),
    FeaturePoint("2.7", "midpoint of 2.2 and 2.5, upper inner lip", 82),
    FeaturePoint("2.8", "midpoint of 2.3 and 2.4, lower inner lip", 317),
    FeaturePoint("2.9", "midpoint of 2.3 and 2.5, lower inner lip", 87),
    FeaturePoint("2.10", "chin boss", 199),
    # group 3: eyes
    FeaturePoint("3.1", "top of the left eyelid", 386),
    FeaturePoint("3.2", "top of the right eyelid", 159),
    FeaturePoint("3.3", "bottom of the left eyelid", 374),
    FeaturePoint("3.4", "bottom of the right eyelid", 145),
    FeaturePoint("3.5", "centre of the left pupil", 473),
    FeaturePoint("3.6", "centre of the right pupil", 468),
    FeaturePoint("3.7", "outer corner of the left eye", 263),
    FeaturePoint("3.8", "outer corner of the right eye", 33),
    FeaturePoint("3.11", "inner corner of the left eye", 362),
    FeaturePoint("3.12", "inner corner of the right eye", 133),
    # group 4: eyebrows
    FeaturePoint("4.1", "inner end of the left eyebrow", 336),
    FeaturePoint("4.2", "inner end of the right eyebrow", 107),
    FeaturePoint("4.3", "middle of the left eyebrow", 334),
    FeaturePoint("4.4", "middle of the right eyebrow", 105),
    FeaturePoint("4.5", "outer end of the left eyebrow", 300),
    FeaturePoint("4.6", "outer end of the right eyebrow", 70),
    # group 5: cheeks (5.3/5.4 are not tracked by the paper's analyzer; FAPs 41/42 are inferred)
    FeaturePoint("5.1", "left cheek (puff)", 411, tracked=False),
    FeaturePoint("5.2", "right cheek (puff)", 187, tracked=False),
    FeaturePoint("5.3", "left cheek (lift)", 425, tracked=False),
    FeaturePoint("5.4", "right cheek (lift)", 205, tracked=False),
    # group 8: outer lips
    FeaturePoint("8.1", "middle of the upper outer lip", 0),
    FeaturePoint("8.2", "middle of the lower outer lip", 17),
    FeaturePoint("8.3", "left corner of the outer lip contour", 291),
    FeaturePoint("8.4", "right corner of the outer lip contour", 61),
    FeaturePoint("8.5", "midpoint of 8.3 and 8.1, upper outer lip", 267),
    FeaturePoint("8.6", "midpoint of 8.4 and 8.1, upper outer lip", 37),
    FeaturePoint("8.7", "midpoint of 8.3 and 8.2, lower outer lip", 314),
    FeaturePoint("8.8", "midpoint of 8.4 and 8.2, lower outer lip", 84),
    # group 9: nose
    FeaturePoint("9.1", "left nostril border", 358),
    FeaturePoint("9.2", "right nostril border", 129),
    FeaturePoint("9.3", "nose tip", 1),
    FeaturePoint("9.12", "middle of the nose bridge", 6),
    FeaturePoint("9.13", "left upper side of the nose", 437),
    FeaturePoint("9.14", "right upper side of the nose", 217),
    FeaturePoint("9.15", "bottom of the nose (between the nostrils)", 2),
)

FEATURE_POINTS: dict[str, FeaturePoint] = {p.name: p for p in _POINTS}

# Sec. IV-C: the seven most rigid points under expression, the pose's control points:
# the four eye corners and three points on the nose.
POSE_CONTROL_POINTS: tuple[str, ...] = ("3.7", "3.11", "3.12", "3.8", "9.12", "9.3", "9.15")


def landmark(name: str) -> int:
    """MediaPipe landmark index of an MPEG-4 feature point ("3.5" -> 473)."""
    return FEATURE_POINTS[name].landmark
