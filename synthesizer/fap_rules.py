"""The per-FAP settings of the face model's animation tables (`synthesizer.deformation`): one
table, `FAP_RULES`, of what each FAP's region, trajectory and breakpoints are made of.

A FAP the table does not list gets `FapRule()`: a generic blob around its feature point,
moving along its MPEG-4 direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol.vocabulary import ANGULAR_UNIT_RAD

SQUEEZE_KNEES = (80.0, 160.0)  # ES: where the brow-squeeze table bends (see `FaceRig.trajectory`)
CORNER_KNEE = 400.0  # MNS: where the mouth-corner-raise table bends
JAW_CORNER_HOLD = 0.5  # how much less than the lower lip's middle the jaw drags the mouth corners


@dataclass(frozen=True)
class FapRule:
    """How one FAP deforms the face: the settings its region, trajectory and table are built from.

    region: "blob" (a raised cosine around the feature point, masked as below), "upper_lid" /
        "lower_lid" (the lid between its margins, `FaceRig._lid_weights`), "jaw" (a rotation of
        the lower lip, chin and jaw plate, `FaceRig._jaw_table`) or "eyeball" (the ball turns
        about its centre, `FaceRig._eyeball_table`).
    radii: (3,) cm, the blob's ellipsoid.
    area: the part of the face a blob may move: "skin", "upper_lip" or "lower_lip".
    midline_fade: cm; a blob on one side fades to 0 at the midline over this width (brows drawn
        together, nostril wings) instead of the usual soft half-face mask.
    above_lids: a blob stops above the upper lid (the brows do not drag the lids).
    whole_lip: the outer lip point ("8.1", "8.2") a lip-middle FAP carries along with its inner
        one: the blob is centred between the two and flat (weight 1) from one to the other, so
        the lip moves as a whole, as the analyzer measures it (on the outer contour, Table III).
    trajectory: how the feature point moves with the amplitude (`FaceRig.trajectory`): "line",
        "lid_arc" (over the eyeball), "squeeze" (saturating at SQUEEZE_KNEES), "corner_stretch"
        (wrapping back around the face), "corner_raise" (slope halves beyond CORNER_KNEE),
        "cheek_lift" (bulging forward).
    breakpoints: the table's amplitudes (FAPU), containing 0; None: (-1024, 0, 1024), or (0, 1024)
        for a unidirectional FAP.
    """

    region: str = "blob"
    radii: tuple[float, float, float] = (1.5, 1.5, 1.5)
    area: str = "skin"
    midline_fade: float | None = None
    above_lids: bool = False
    whole_lip: str | None = None
    trajectory: str = "line"
    breakpoints: tuple[float, ...] | None = None


_LID_BREAKPOINTS = (-512.0, -256.0, 0.0, 256.0, 512.0, 768.0, 1024.0, 1280.0)
_UPPER_LID = FapRule(region="upper_lid", trajectory="lid_arc", breakpoints=_LID_BREAKPOINTS)
_LOWER_LID = FapRule(region="lower_lid", trajectory="lid_arc", breakpoints=_LID_BREAKPOINTS)
_UPPER_LIP_MIDDLE = FapRule(radii=(2.3, 1.7, 2.0), area="upper_lip", whole_lip="8.1")
_LOWER_LIP_MIDDLE = FapRule(radii=(2.3, 1.6, 2.0), area="lower_lip", whole_lip="8.2")
# Outer lip corners: both lips and the cheek beside them.
_CORNER_STRETCH = FapRule(radii=(3.0, 3.0, 2.6), trajectory="corner_stretch")
_CORNER_RAISE = FapRule(radii=(3.0, 3.0, 2.6), trajectory="corner_raise",
                        breakpoints=(-1024.0, -CORNER_KNEE, 0.0, CORNER_KNEE, 1024.0))
_BROW = FapRule(radii=(1.9, 1.7, 1.8), above_lids=True)
# A squeeze fades toward the midline, so the two brows never fold over it.
_SQUEEZE = FapRule(radii=(1.9, 1.7, 1.8), above_lids=True, midline_fade=1.8, trajectory="squeeze",
                   breakpoints=(-1024.0, 0.0, *SQUEEZE_KNEES, 1024.0))
_CHEEK = FapRule(radii=(2.3, 2.2, 2.2), area="upper_lip", trajectory="cheek_lift")  # above the lips
_NOSTRIL = FapRule(radii=(1.0, 1.0, 1.2), midline_fade=0.45)
# Eyeballs (AU = 1e-5 rad): breakpoints every 15 degrees out to 47, where an eye stops turning.
_EYEBALL_TURNS = tuple(round(np.radians(d) / ANGULAR_UNIT_RAD) for d in (-47.0, -30.0, -15.0, 0.0, 15.0, 30.0, 47.0))
_EYEBALL = FapRule(region="eyeball", breakpoints=tuple(float(a) for a in _EYEBALL_TURNS))

#: The per-FAP settings; a FAP not listed gets `FapRule()` (a generic blob moving in a line).
FAP_RULES: dict[int, FapRule] = {
    3: FapRule(region="jaw", breakpoints=(0.0, 256.0, 512.0, 1024.0, 1536.0, 2048.0)),
    4: _UPPER_LIP_MIDDLE, 17: _UPPER_LIP_MIDDLE,
    5: _LOWER_LIP_MIDDLE, 16: _LOWER_LIP_MIDDLE,
    18: FapRule(radii=(2.6, 1.8, 2.5), area="lower_lip"),  # chin boss
    19: _UPPER_LID, 20: _UPPER_LID, 21: _LOWER_LID, 22: _LOWER_LID,
    31: _BROW, 32: _BROW, 35: _BROW, 36: _BROW, 37: _SQUEEZE, 38: _SQUEEZE,
    41: _CHEEK, 42: _CHEEK,
    53: _CORNER_STRETCH, 54: _CORNER_STRETCH, 59: _CORNER_RAISE, 60: _CORNER_RAISE,
    61: _NOSTRIL, 62: _NOSTRIL,
    23: _EYEBALL, 24: _EYEBALL, 25: _EYEBALL, 26: _EYEBALL,
}


def fap_rule(fap: int) -> FapRule:
    """The settings of one FAP (`FAP_RULES`, or the generic default)."""
    return FAP_RULES.get(fap, FapRule())
