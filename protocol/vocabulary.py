"""The MPEG-4 vocabulary: expressions, FAPUs and the 68 FAPs.

One source of truth for both ends.  The FAP table itself is data
(``data/mpeg4_faps.tsv``, ISO/IEC 14496-2 Annex C); this module parses it once.

Conventions used everywhere in ninebyte:
* "left" and "right" are the face's own left and right (as in the standard).
* The face frame is x toward the face's left, y up, z forward (out of the face,
  toward the camera for a frontal face).  A FAP's positive direction
  (up/left/forward) is the positive axis; down/right/backward the negative one.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

# Wire order of the six probabilities (bytes 0-5 of a frame). Never reorder.
EXPRESSIONS: tuple[str, ...] = ("happiness", "sadness", "anger", "disgust", "fear", "surprise")

# Short names used in the paper's figures (Fig. 8).
EXPRESSION_ABBREVIATIONS: dict[str, str] = {
    "happiness": "HAP", "sadness": "SAD", "anger": "ANG",
    "disgust": "DIS", "fear": "FEA", "surprise": "SUP",
}

# Table II: each FAPU is a neutral-face distance divided by 1024 (AU is an angle).
FAPUS: dict[str, str] = {
    "IRISD": "iris diameter: Dy(3.1, 3.3) and Dy(3.2, 3.4) on the neutral face, / 1024",
    "ES": "eye separation: Dx(3.5, 3.6) (pupils), / 1024",
    "ENS": "eye-nose separation: Dy(3.5/3.6, 9.15), / 1024",
    "MNS": "mouth-nose separation: Dy(9.15, 2.2), / 1024",
    "MW": "mouth width: Dx(8.3, 8.4), / 1024",
    "AU": "angular unit, 1e-5 rad",
}
FAPU_DIVISOR = 1024.0
ANGULAR_UNIT_RAD = 1e-5
# The feature points Table II measures.
FAPU_POINTS: tuple[str, ...] = ("3.1", "3.2", "3.3", "3.4", "3.5", "3.6", "9.15", "2.2", "8.3", "8.4")


class DegenerateFaceError(ValueError):
    """A neutral face whose Table II distance is about zero (eyes closed, no face)."""


def fapus_from_points(points: Mapping[str, Sequence[float]]) -> dict[str, float]:
    """Table II: each FAPU of a neutral, pose-free face, in the points' own unit per FAPU.

    points: feature-point name -> (x, y, z) in the face frame (at least `FAPU_POINTS`).  IRISD is
    the mean of both eyes' lid distances Dy(3.1, 3.3), Dy(3.2, 3.4); ENS uses the pupils' mean
    height against 9.15.  Distances are absolute, so a unit is positive whichever way the points
    are mirrored; one about zero raises `DegenerateFaceError`.  AU is `ANGULAR_UNIT_RAD`.
    """
    x = {n: float(points[n][0]) for n in FAPU_POINTS}
    y = {n: float(points[n][1]) for n in FAPU_POINTS}
    distances = {
        "IRISD": (abs(y["3.1"] - y["3.3"]) + abs(y["3.2"] - y["3.4"])) / 2,
        "ES": abs(x["3.5"] - x["3.6"]),
        "ENS": abs((y["3.5"] + y["3.6"]) / 2 - y["9.15"]),
        "MNS": abs(y["9.15"] - y["2.2"]),
        "MW": abs(x["8.3"] - x["8.4"]),
    }
    for name, value in distances.items():
        if not value > 1e-6:
            raise DegenerateFaceError(f"a degenerate {name} ({value:.3g})")
    return {**{k: v / FAPU_DIVISOR for k, v in distances.items()}, "AU": ANGULAR_UNIT_RAD}

# Axis letter of the face frame -> coordinate index of an (..., 3) array.
AXIS_INDEX: dict[str, int] = {"x": 0, "y": 1, "z": 2}

# Direction word in the FAP table -> (axis, sign) in the face frame.
DIRECTIONS: dict[str, tuple[str, int]] = {
    "up": ("y", +1), "down": ("y", -1),
    "left": ("x", +1), "right": ("x", -1),
    "forward": ("z", +1), "backward": ("z", -1),
}


@dataclass(frozen=True)
class Fap:
    number: int
    name: str
    fapu: str | None  # None for the two high-level FAPs
    bidirectional: bool | None
    positive_direction: str | None
    feature_point: str | None  # "group.index"
    quant_step: int

    @property
    def axis_sign(self) -> tuple[str, int] | None:
        """(axis, sign) of the positive direction in the face frame, or None if not a translation."""
        return DIRECTIONS.get(self.positive_direction or "")


def _load_faps() -> dict[int, Fap]:
    path = Path(__file__).with_name("data") / "mpeg4_faps.tsv"
    faps: dict[int, Fap] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f, delimiter="\t"):
            dash = lambda v: None if v == "-" else v  # noqa: E731 - tiny local parser
            faps[int(row["fap"])] = Fap(
                number=int(row["fap"]),
                name=row["name"],
                fapu=dash(row["fapu"]),
                bidirectional=None if row["uni_bi"] == "-" else row["uni_bi"] == "B",
                positive_direction=dash(row["positive_direction"]),
                feature_point=dash(row["feature_point"]),
                quant_step=int(row["quant_step"]),
            )
    if sorted(faps) != list(range(1, 69)):
        raise RuntimeError(f"{path}: expected FAPs 1..68")
    return faps


FAPS: dict[int, Fap] = _load_faps()
FAP_BY_NAME: dict[str, Fap] = {f.name: f for f in FAPS.values()}

# Table I: the 27 FAPs associated with the six expressions, by feature-point group.
TABLE_I: dict[int, tuple[str, ...]] = {
    2: ("open_jaw", "raise_b_midlip", "stretch_r_cornerlip", "raise_l_cornerlip", "raise_r_cornerlip",
        "push_b_lip", "stretch_l_cornerlip", "depress_chin"),
    3: ("close_t_l_eyelid", "close_t_r_eyelid", "close_b_l_eyelid", "close_b_r_eyelid"),
    4: ("raise_l_i_eyebrow", "raise_r_i_eyebrow", "raise_l_o_eyebrow", "raise_r_o_eyebrow",
        "squeeze_l_eyebrow", "squeeze_r_eyebrow"),
    5: ("lift_l_cheek", "lift_r_cheek"),
    8: ("raise_b_midlip_o", "stretch_l_cornerlip_o", "stretch_r_cornerlip_o", "raise_l_cornerlip_o",
        "raise_r_cornerlip_o"),
    9: ("stretch_l_nose", "stretch_r_nose"),
}
EXPRESSION_FAPS: tuple[Fap, ...] = tuple(FAP_BY_NAME[n] for names in TABLE_I.values() for n in names)
assert len(EXPRESSION_FAPS) == 27
