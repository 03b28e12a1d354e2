"""protocol.model.direct_reading and how an own-measured still is read with it: the BN's likelihood ** a times the
reading ** b; video frames and generic stills do not read it (the generic stills' reading:
test_generic_direct_reading)."""

import numpy as np
import pytest

from protocol.model import ExpressionFilter
from protocol.facs import EXTRA_KEYS
from protocol.model.direct_reading import DirectReading, DirectReadingError, extras_vector
from protocol.model.model import ExpressionModel, ModelError
from protocol.model.structure import MEASURE_KEYS
from tests.model.test_dynamics import apex_values

KEYS = ("3", "53", "59", "31")


def _reading(exponent=1.0, favour=0):
    """A reading whose P rises with FAP 3 toward expression `favour`."""
    weights = np.zeros((len(KEYS) + 1, 6))
    weights[0, favour] = 2.0
    return DirectReading(KEYS, np.zeros(len(KEYS)), np.full(len(KEYS), 10.0), weights, exponent, "test")


def _values(**faps):
    x = np.full(len(MEASURE_KEYS), np.nan)
    for k, v in faps.items():
        x[MEASURE_KEYS.index(k.lstrip("f"))] = v
    return x


def test_the_reading_is_a_softmax_of_the_standardised_faps_and_an_unobserved_fap_adds_nothing():
    r = _reading()
    lp = r.log_posteriors(_values(f3=20.0))[0]
    want = np.zeros(6)
    want[0] = 2.0 * 20.0 / 10.0
    np.testing.assert_allclose(lp, want - np.log(np.exp(want).sum()))
    np.testing.assert_allclose(r.log_posteriors(_values())[0], np.log(np.full(6, 1 / 6)))  # all unobserved: uniform


def _with_extras(exponent=1.0, favour=3):
    """A reading of FAP 3 and two extra measures; the inner lip's FAP 8 (lowered) favours `favour`."""
    extras = ("8", "nostril_l_up")
    weights = np.zeros((len(KEYS) + len(extras) + 1, 6))
    weights[len(KEYS), favour] = 1.5
    n = len(KEYS) + len(extras)
    return DirectReading(KEYS, np.zeros(n), np.full(n, 10.0), weights, exponent, "test", extras=extras)


def _extras(**faps):
    x = np.full(len(EXTRA_KEYS), np.nan)
    for k, v in faps.items():
        x[EXTRA_KEYS.index(k.lstrip("f"))] = v
    return x[None]


def test_extra_measures_are_read_in_their_place_and_unmeasured_ones_add_nothing():
    r = _with_extras()
    lp = r.log_posteriors(_values(), extras=_extras(f8=20.0))[0]
    want = np.zeros(6)
    want[3] = 1.5 * 20.0 / 10.0
    np.testing.assert_allclose(lp, want - np.log(np.exp(want).sum()))
    # another extra measure's column, and none given at all, read nothing
    uniform = np.log(np.full(6, 1 / 6))
    np.testing.assert_allclose(r.log_posteriors(_values(), extras=_extras(f9=20.0))[0], uniform)
    np.testing.assert_allclose(r.log_posteriors(_values())[0], uniform)
    back = DirectReading.from_json(r.json_object())
    assert back.extras == r.extras
    np.testing.assert_array_equal(back.log_posteriors(_values(), extras=_extras(f8=5.0)),
                                  r.log_posteriors(_values(), extras=_extras(f8=5.0)))
    with pytest.raises(DirectReadingError, match="extra"):
        DirectReading(KEYS, np.zeros(5), np.ones(5), np.zeros((6, 6)), 1.0, extras=("3",))  # a BN measure is no extra


def test_a_still_hands_its_extra_measures_to_the_reading_by_key(model):
    m = model.replace(direct_reading=_with_extras(1.0, favour=3))
    values = dict(zip(MEASURE_KEYS, apex_values(model, "happiness")))
    f = ExpressionFilter(m)
    plain, lowered = f.classify(values), f.classify(values, extras={"8": 30.0})
    assert lowered[3] > plain[3]
    np.testing.assert_array_equal(f.classify(values, extras={}), plain)  # none measured: as none given
    np.testing.assert_array_equal(extras_vector({"8": 30.0, "9": None}), _extras(f8=30.0)[0])
    np.testing.assert_array_equal(extras_vector({"8": 30.0, "9": float("inf")}), _extras(f8=30.0)[0])  # as FAPs
    with pytest.raises(ValueError, match="unknown extra measure"):
        extras_vector({"3": 1.0})  # a FAP of the BN is no extra measure
    with pytest.raises(ValueError, match="not a number"):
        extras_vector({"8": "wide"})
    # video frames never read them (nor the reading): the filter's update takes none
    np.testing.assert_array_equal(ExpressionFilter(m).update(values), ExpressionFilter(model).update(values))


def test_the_intercept_is_no_evidence_a_still_with_nothing_observed_reads_as_the_bn_alone(model):
    weights = _reading().weights.copy()
    weights[-1] = [3.0, 0, 0, 0, 0, -1.0]  # a training set's class balance
    r = DirectReading(KEYS, np.zeros(len(KEYS)), np.full(len(KEYS), 10.0), weights, 1.0)
    assert np.ptp(r.log_posteriors(_values())[0]) > 1.0
    np.testing.assert_allclose(np.ptp(r.log_evidence(_values())[0]), 0.0, atol=1e-12)
    ev = r.log_evidence(_values(f3=20.0))[0]
    np.testing.assert_allclose(ev - ev[1], [2.0 * 20.0 / 10.0, 0, 0, 0, 0, 0], atol=1e-12)  # the slope's, not the bias's
    m = model.replace(direct_reading=r)
    np.testing.assert_allclose(ExpressionFilter(m).classify({}), np.full(6, 1 / 6), atol=1e-12)


def test_json_round_trip_and_malformed_readings_are_refused():
    r = _reading(0.7)
    back = DirectReading.from_json(r.json_object())
    assert back.keys == r.keys and back.exponent == 0.7
    np.testing.assert_array_equal(back.weights, r.weights)
    bad = r.json_object()
    bad["weights"] = bad["weights"][:-1]
    with pytest.raises(DirectReadingError, match="weights"):
        DirectReading.from_json(bad)
    with pytest.raises(DirectReadingError, match="keys"):
        DirectReading(("99",), [0.0], [1.0], np.zeros((2, 6)), 1.0)
    with pytest.raises(DirectReadingError, match="exponent"):
        r.replace(exponent=-1.0)
    with pytest.raises(DirectReadingError, match="malformed"):
        DirectReading.from_json({"keys": KEYS})


def test_a_model_file_keeps_its_reading_and_the_fingerprint_covers_it(model, tmp_path):
    with_reading = model.replace(direct_reading=_reading(0.5))
    with_reading.save(tmp_path)
    loaded = ExpressionModel.load(tmp_path)
    assert loaded.direct_reading.exponent == 0.5 and loaded.fingerprint == with_reading.fingerprint
    assert model.replace(direct_reading=_reading(0.6)).fingerprint != with_reading.fingerprint
    assert model.replace(direct_reading=None).fingerprint != with_reading.fingerprint
    (tmp_path / "expression_model.json").write_text(
        (tmp_path / "expression_model.json").read_text().replace('"exponent": 0.5', '"exponent": -0.5'))
    with pytest.raises(ModelError, match="exponent"):
        ExpressionModel.load(tmp_path)


def test_an_own_still_is_the_bn_tempered_times_the_reading_to_its_exponent(model):
    bn = model.replace(direct_reading=None)
    with_reading = model.replace(direct_reading=_reading(0.8, favour=5))
    values = dict(zip(MEASURE_KEYS, apex_values(model, "happiness")))
    values["3"] = 30.0
    p_bn = ExpressionFilter(bn).classify(values)
    q = np.exp(with_reading.direct_reading.log_evidence(bn.values_vector(values)))[0]
    want = p_bn * q ** 0.8
    np.testing.assert_allclose(ExpressionFilter(with_reading).classify(values), want / want.sum(), rtol=1e-9)


def test_video_frames_and_generic_stills_do_not_read_the_own_reading(model):
    bn = model.replace(direct_reading=None)
    with_reading = model.replace(direct_reading=_reading(2.0, favour=5))
    values = dict(zip(MEASURE_KEYS, apex_values(model, "happiness")))
    values["3"] = 30.0  # what the reading reads as surprise
    a, b = ExpressionFilter(bn), ExpressionFilter(with_reading)
    for t in range(5):
        np.testing.assert_array_equal(a.update(values, t / 30), b.update(values, t / 30))
    np.testing.assert_array_equal(ExpressionFilter(bn).classify(values, "generic"),
                                  ExpressionFilter(with_reading).classify(values, "generic"))
    assert ExpressionFilter(with_reading).classify(values)[5] > ExpressionFilter(bn).classify(values)[5]


def test_the_committed_model_reads_own_stills_both_ways(model):
    """What the build fitted is what ships: a reading with a positive exponent over the measured FAPs."""
    r = model.direct_reading
    assert r is not None and r.exponent > 0 and set(r.keys) <= set(MEASURE_KEYS)
    assert {"4i", "5i", "8", "9"} <= set(r.extras) <= set(EXTRA_KEYS)  # the inner lip, read beside the FAPs
    assert model.generic_direct_reading.extras == ()  # not the generic stills' (lab/model/README.md)
    assert "41" not in r.keys  # the cheeks are never measured: no column for them
    assert "direct_reading" in model.provenance
