"""FACS action units and how they meet the FAPs: the paper's Tables III, IV and V.

`MEASURES` are the observable quantities of the expression model (Table III): one
per FAP, plus the paper's "opposite direction" variants 5_, 19_, 20_, 31_, 32_,
53_, 54_, 59_, 60_ as distinct quantities.  Each is a signed distance between a
moving feature point and a rigid reference along one axis of the pose-free face
frame (see `protocol.vocabulary`), relative to the neutral face, in FAPU:

    value = sign * ((p[point] - p[reference])[axis] - neutral) / FAPU

with `sign` taken from the FAP's positive direction, so a positive value always
means "the FAP acts" (an opposite variant is the same distance with the other sign).

Where Table III is ambiguous or degenerate we decided, and say so here:
* Signed distances replace the table's absolute ones (|x1 - x0| cannot tell a
  squeeze from a spread when the points cross); the reference points are the
  standard's same-side eye corners (the paper's numbering of 3.8/3.12 is swapped
  against ISO/IEC 14496-2, which we follow).
* 16/17 (push_b_lip/push_t_lip) move forward in the standard; Table III measures them
  with the same Dy as 5/4. The tracker gives depth, so we measure them along z.
* 18 (depress_chin) moves the chin boss 2.10 up; Table III reuses Dy(8.2, 9.15),
  the same distance as FAP 5. We measure 2.10 against 9.15.
* 61/62 (stretch_*_nose) move the nostril borders 9.1/9.2 sideways in the standard;
  we measure that lateral distance, so both ends mean the same motion by FAP 61.
* AU16 (lower lip depressor) lowers the lower lip: Table III lists FAP 5 (raise) for
  it; we wire it to 5_ (lower), the direction the muscle moves.
* 41/42 (cheeks) are in the model but not measured (Sec. IV-A): the synthesizer infers them.
* AU6 (cheek raiser) also codes 21/22: the raised cheek pushes the lower lid up (FACS), the
  motion that tells a smile's narrowed eyes from lids lowered alone.  Table III gives AU6
  only the upper lids (19/20) and the cheeks, and the data (lab/model/README.md) then had to
  explain the lowered upper lids of sadness and disgust by a cheek raise, so the synthesizer
  lifted the cheeks for a sad face more than for a smile.
* AU43 (eyes closed: the upper lid lowered without the cheek, FACS 41-43) is ours, beyond
  Table IV: it codes 19/20 alone.  Table V lists it for no expression; the model links it to
  every expression with a low prior and lets the data say where the lids drop (sadness,
  disgust; a blink or shut eyes on video, which is no expression at all).
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.vocabulary import EXPRESSIONS, FAPS

# Table IV
ACTION_UNITS: dict[int, str] = {
    1: "inner brow raiser", 2: "outer brow raiser", 4: "brow lowerer", 5: "upper lid raiser",
    6: "cheek raiser", 7: "lid tightener", 9: "nose wrinkler", 10: "upper lip raiser",
    12: "lip corner puller", 15: "lip corner depressor", 16: "lower lip depressor", 17: "chin raiser",
    20: "lip stretcher", 23: "lip tightener", 24: "lip pressor", 25: "lips part",
    26: "jaw drop", 27: "mouth stretch", 43: "eyes closed",
}

# Table V: primary and auxiliary AUs per expression. A tuple of several AUs is a
# combination ("1+2"): it counts only when all of them act together.
AUGroup = tuple[int, ...]


@dataclass(frozen=True)
class ExpressionAUs:
    primary: tuple[AUGroup, ...]
    auxiliary: tuple[AUGroup, ...]


TABLE_V: dict[str, ExpressionAUs] = {
    "happiness": ExpressionAUs(primary=((6,), (12,)), auxiliary=((25,), (26,), (16,))),
    "sadness": ExpressionAUs(primary=((1,), (15,), (17,)), auxiliary=((4,), (7,), (25,), (26,))),
    "anger": ExpressionAUs(primary=((2,), (4,), (7,), (23,), (24,)), auxiliary=((17,), (25,), (26,), (16,))),
    "disgust": ExpressionAUs(primary=((9,), (10,)), auxiliary=((17,), (25,), (26,))),
    "fear": ExpressionAUs(primary=((20,), (1, 5), (5, 7)), auxiliary=((4,), (5,), (7,), (25,), (26,))),
    "surprise": ExpressionAUs(primary=((5,), (26,), (27,), (1, 2)), auxiliary=()),
}
assert tuple(TABLE_V) == tuple(sorted(TABLE_V, key=EXPRESSIONS.index))


@dataclass(frozen=True)
class FapMeasure:
    key: str  # "31", or "31_" for the opposite-direction variant
    fap: int | None  # the MPEG-4 FAP number it belongs to (None: an `EXTRA_MEASURES` distance that is no FAP)
    opposite: bool
    name: str
    point: str  # moving feature point
    reference: str  # rigid (or less mobile) reference point
    axis: str  # "x", "y" or "z" of the pose-free face frame
    sign: int  # +1: the quantity grows with (point - reference)[axis]
    fapu: str
    measured: bool = True  # False: the analyzer never observes it (cheeks)

    @property
    def column(self) -> str:
        """CSV column name: fap_31, fap_31_."""
        return f"fap_{self.key}"


def _measure(fap: int, reference: str, point: str | None = None, axis: str | None = None,
             measured: bool = True, key: str | None = None) -> FapMeasure:
    f = FAPS[fap]
    std_axis, sign = f.axis_sign  # type: ignore[misc]
    return FapMeasure(key or str(fap), fap, False, f.name, point or f.feature_point, reference,  # type: ignore[arg-type]
                      axis or std_axis, sign, f.fapu, measured)  # type: ignore[arg-type]


def _opposite(m: FapMeasure, name: str) -> FapMeasure:
    return FapMeasure(m.key + "_", m.fap, True, name, m.point, m.reference, m.axis, -m.sign, m.fapu, m.measured)


_BASE = {
    m.key: m
    for m in (
        # Paper's Table III measures the mouth on the outer lip contour (group 8).
        _measure(3, "8.1", point="8.2"),  # open_jaw: lower lip away from upper lip (down)
        _measure(4, "9.15", point="8.1"),  # lower_t_midlip
        _measure(5, "9.15", point="8.2"),  # raise_b_midlip
        _measure(16, "9.15", point="8.2"),  # push_b_lip (forward, z)
        _measure(17, "9.15", point="8.1"),  # push_t_lip (forward, z)
        _measure(18, "9.15"),  # depress_chin: 2.10 up
        _measure(19, "3.11"),  # close_t_l_eyelid: 3.1 down
        _measure(20, "3.12"),  # close_t_r_eyelid: 3.2 down
        _measure(21, "3.11"),  # close_b_l_eyelid: 3.3 up
        _measure(22, "3.12"),  # close_b_r_eyelid: 3.4 up
        _measure(31, "3.11"),  # raise_l_i_eyebrow: 4.1 up
        _measure(32, "3.12"),  # raise_r_i_eyebrow: 4.2 up
        _measure(35, "3.7"),  # raise_l_o_eyebrow: 4.5 up
        _measure(36, "3.8"),  # raise_r_o_eyebrow: 4.6 up
        _measure(37, "9.12"),  # squeeze_l_eyebrow: 4.1 toward the midline
        _measure(38, "9.12"),  # squeeze_r_eyebrow: 4.2 toward the midline
        _measure(41, "3.7", measured=False),  # lift_l_cheek: 5.3 up
        _measure(42, "3.8", measured=False),  # lift_r_cheek: 5.4 up
        _measure(53, "9.15"),  # stretch_l_cornerlip_o: 8.3 left
        _measure(54, "9.15"),  # stretch_r_cornerlip_o: 8.4 right
        _measure(59, "3.11"),  # raise_l_cornerlip_o: 8.3 up
        _measure(60, "3.12"),  # raise_r_cornerlip_o: 8.4 up
        _measure(61, "9.15"),  # stretch_l_nose: 9.1 left
        _measure(62, "9.15"),  # stretch_r_nose: 9.2 right
    )
}

_OPPOSITE_NAMES = {
    "5": "lower_b_midlip", "19": "open_t_l_eyelid", "20": "open_t_r_eyelid",
    "31": "lower_l_i_eyebrow", "32": "lower_r_i_eyebrow", "53": "tight_l_cornerlip",
    "54": "tight_r_cornerlip", "59": "lower_l_cornerlip", "60": "lower_r_cornerlip",
}

# Every observable quantity of the model, in a fixed order (CSV columns, model nodes).
MEASURES: dict[str, FapMeasure] = {}
for _key, _m in _BASE.items():
    MEASURES[_key] = _m
    if _key in _OPPOSITE_NAMES:
        MEASURES[_key + "_"] = _opposite(_m, _OPPOSITE_NAMES[_key])
del _key, _m

MEASURED_KEYS: tuple[str, ...] = tuple(k for k, m in MEASURES.items() if m.measured)

# Measured beyond Table III and read by a still's direct reading only (`protocol.model.direct_reading`):
# no AU codes them and the BN has no node for them.  The rest of the mouth's MPEG-4 FAPs (the inner lip
# contour, group 2: the standard's FAPs 4-13; Table III measures the mouth on the outer contour), the
# outer lip's mid points, the mid brows, the nose, and two distances that are no FAP: the nostril wings'
# rise (AU9's nose wrinkle lifts them) and the chin's.  Why only the reading: one at a time none helped
# the regression within tcce_dev, together they raise five of the own stills' six held-out rows and
# lower none (lab/model/README.md), and a BN node would need an AU to code it (Table IV has none for most).
EXTRA_MEASURES: dict[str, FapMeasure] = {
    m.key: m
    for m in (
        _measure(33, "3.11"), _measure(34, "3.12"),  # raise_*_m_eyebrow
        _measure(55, "9.15"), _measure(56, "9.15"), _measure(57, "9.15"), _measure(58, "9.15"),  # outer lip mids
        _measure(4, "9.15", key="4i"), _measure(5, "9.15", key="5i"),  # inner lip midpoints (the standard's 4 / 5)
        *(_measure(f, "9.15") for f in range(6, 12)),  # inner lip corners (x) and mid points (y)
        _measure(12, "3.11"), _measure(13, "3.12"),  # raise_*_cornerlip (inner), against the eye corners
        _measure(63, "3.11"),  # raise_nose
        FapMeasure("nostril_l_up", None, False, "raise_l_nostril", "9.1", "3.11", "y", 1, "ENS"),
        FapMeasure("nostril_r_up", None, False, "raise_r_nostril", "9.2", "3.12", "y", 1, "ENS"),
        FapMeasure("chin_up", None, False, "raise_chin", "2.1", "9.15", "y", -1, "MNS"),
    )
}
EXTRA_KEYS: tuple[str, ...] = tuple(EXTRA_MEASURES)
assert not set(EXTRA_MEASURES) & set(MEASURES)

# The FAPs the measures move (24 of them), ascending: what the synthesizer reconstructs.
USED_FAPS: tuple[int, ...] = tuple(sorted({m.fap for m in MEASURES.values()}))

# Table III: the FAP quantities that code each AU.  AU25/26/27 all move FAP 3 and 5_;
# they differ by how far (slight, middle, large), which the model's CPTs express.
AU_FAPS: dict[int, tuple[str, ...]] = {
    1: ("31", "32"),
    2: ("35", "36"),
    4: ("31_", "32_", "37", "38"),
    5: ("19_", "20_"),
    6: ("19", "20", "21", "22", "41", "42"),
    7: ("21", "22"),
    9: ("61", "62"),
    10: ("59", "60"),
    12: ("59", "60", "53", "54"),
    15: ("59_", "60_"),
    16: ("5_", "16"),
    17: ("18",),
    20: ("53", "54", "5"),
    23: ("53_", "54_"),
    24: ("4", "16", "17"),
    25: ("3", "5_"),
    26: ("3", "5_"),
    27: ("3", "5_"),
    43: ("19", "20"),
}
# How far AU25/26/27 open the mouth: the FAP-3 level each one points to.
MOUTH_OPENING_LEVEL: dict[int, str] = {25: "low", 26: "middle", 27: "high"}

assert set(AU_FAPS) == set(ACTION_UNITS)
assert all(k in MEASURES for keys in AU_FAPS.values() for k in keys)
assert {au for e in TABLE_V.values() for g in e.primary + e.auxiliary for au in g} <= set(ACTION_UNITS)
