"""The MPEG-4 vocabulary, the FACS tables and the feature-point map agree with each other
and with the geometry of the tracker's canonical face."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.facs import ACTION_UNITS, AU_FAPS, MEASURED_KEYS, MEASURES, TABLE_V
from protocol.feature_points import FEATURE_POINTS, POSE_CONTROL_POINTS
from protocol.vocabulary import (ANGULAR_UNIT_RAD, EXPRESSION_FAPS, EXPRESSIONS, FAPS, FAPU_DIVISOR, FAPUS,
                                 DegenerateFaceError, fapus_from_points)


def test_wire_order_of_expressions_is_fixed():
    assert EXPRESSIONS == ("happiness", "sadness", "anger", "disgust", "fear", "surprise")


def test_fap_table_is_complete_and_typed():
    assert sorted(FAPS) == list(range(1, 69))
    for fap in FAPS.values():
        if fap.number > 2:  # low-level FAPs carry a unit and a direction
            assert fap.fapu in FAPUS
            assert fap.feature_point is not None
    assert {f.number for f in EXPRESSION_FAPS} >= {3, 5, 19, 20, 21, 22, 31, 32, 35, 36, 37, 38, 41, 42, 59, 60}
    assert len(EXPRESSION_FAPS) == 27


def test_table_iii_opposite_variants_are_distinct_quantities():
    for base in ("5", "31", "32", "53", "54", "59", "60"):
        plain, opposite = MEASURES[base], MEASURES[base + "_"]
        assert opposite.fap == plain.fap and opposite.opposite and not plain.opposite
        assert opposite.sign == -plain.sign
        assert (opposite.point, opposite.reference, opposite.axis) == (plain.point, plain.reference, plain.axis)
    assert not MEASURES["41"].measured and not MEASURES["42"].measured
    assert "41" not in MEASURED_KEYS and "3" in MEASURED_KEYS


def test_measure_signs_follow_the_standard_directions():
    for m in MEASURES.values():
        axis, sign = FAPS[m.fap].axis_sign
        if m.fap not in (3,):  # open_jaw is measured on the lips, still along its own axis
            assert m.axis == axis
        assert m.sign == (-sign if m.opposite else sign)
        assert m.fapu == FAPS[m.fap].fapu


def test_every_au_of_table_v_is_coded_by_faps():
    used = {au for e in TABLE_V.values() for group in e.primary + e.auxiliary for au in group}
    assert set(ACTION_UNITS) - used == {43}  # eyes closed: ours, beyond Table IV (see protocol.facs)
    assert all(AU_FAPS[au] for au in ACTION_UNITS)
    assert set(TABLE_V) == set(EXPRESSIONS)


def test_every_point_used_is_mapped():
    for m in MEASURES.values():
        assert m.point in FEATURE_POINTS and m.reference in FEATURE_POINTS
    assert len(POSE_CONTROL_POINTS) == 7
    indices = [p.landmark for p in FEATURE_POINTS.values()]
    assert len(set(indices)) == len(indices)
    assert all(0 <= i < 478 for i in indices)


@pytest.fixture(scope="module")
def canonical():
    from protocol.canonical_face import load_canonical_face

    return load_canonical_face().vertices


def _p(canonical, name):
    return canonical[FEATURE_POINTS[name].landmark]


LEFT_RIGHT_PAIRS = [("2.4", "2.5"), ("3.1", "3.2"), ("3.3", "3.4"), ("3.5", "3.6"), ("3.7", "3.8"),
                    ("3.11", "3.12"), ("4.1", "4.2"), ("4.3", "4.4"), ("4.5", "4.6"), ("5.3", "5.4"),
                    ("8.3", "8.4"), ("9.1", "9.2"), ("9.13", "9.14")]


@pytest.mark.parametrize("left,right", LEFT_RIGHT_PAIRS)
def test_left_points_lie_on_the_faces_left(canonical, left, right):
    # face frame: +x is the face's own left; a pair is mirror images about the midline
    l, r = _p(canonical, left), _p(canonical, right)
    assert l[0] > 0 > r[0]
    assert abs(l[0] + r[0]) < 0.25 * abs(l[0] - r[0]) + 0.3
    assert abs(l[1] - r[1]) < 0.5


@pytest.mark.parametrize("upper,lower", [("3.1", "3.3"), ("3.2", "3.4"), ("4.1", "3.11"), ("4.2", "3.12"),
                                         ("4.5", "3.7"), ("4.6", "3.8"), ("9.15", "8.1"), ("8.1", "2.2"),
                                         ("2.2", "2.3"), ("2.3", "8.2"), ("8.2", "2.10"), ("2.10", "2.1"),
                                         ("9.12", "9.3"), ("3.11", "5.3")])
def test_vertical_order_of_points(canonical, upper, lower):
    assert _p(canonical, upper)[1] > _p(canonical, lower)[1]


def test_corners_and_midline(canonical):
    for outer, inner in (("3.7", "3.11"), ("3.8", "3.12"), ("8.3", "2.4"), ("8.4", "2.5")):
        assert abs(_p(canonical, outer)[0]) > abs(_p(canonical, inner)[0])
    for mid in ("2.1", "2.2", "2.3", "8.1", "8.2", "9.3", "9.12", "9.15"):
        assert abs(_p(canonical, mid)[0]) < 0.3
    # the nose tip is the most forward point of the face
    assert _p(canonical, "9.3")[2] == pytest.approx(canonical[:468, 2].max(), abs=0.5)


def _toy_face() -> dict[str, tuple[float, float, float]]:
    """A face of known Table II distances: IRISD 1, ES 6, ENS 4, MNS 2, MW 5 (x toward the face's left)."""
    pts = {"3.1": (3, 1.5, 0), "3.3": (3, 0.5, 0), "3.2": (-3, 1.5, 0), "3.4": (-3, 0.5, 0),
           "3.5": (3, 1, 0), "3.6": (-3, 1, 0), "9.15": (0, -3, 0), "2.2": (0, -5, 0),
           "8.3": (2.5, -5, 0), "8.4": (-2.5, -5, 0)}
    return pts


def test_table_ii_units_are_neutral_distances_over_1024():
    units = fapus_from_points(_toy_face())
    expected = {"IRISD": 1, "ES": 6, "ENS": 4, "MNS": 2, "MW": 5}
    assert units == {**{k: v / FAPU_DIVISOR for k, v in expected.items()}, "AU": ANGULAR_UNIT_RAD}
    mirrored = {n: (-x, y, z) for n, (x, y, z) in _toy_face().items()}
    assert fapus_from_points(mirrored) == units  # absolute distances: positive either way
    closed = dict(_toy_face(), **{"3.1": (3, 0.5, 0), "3.2": (-3, 0.5, 0)})
    with pytest.raises(DegenerateFaceError, match="IRISD"):
        fapus_from_points(closed)
