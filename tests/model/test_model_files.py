"""The model pair: files, fingerprint, discretization, errors."""

import json

import numpy as np
import pytest

from protocol.model import ExpressionModel, ModelError, load_default_model
from protocol.model.compiled import StructureError
from protocol.model.model import BIF_NAME, DEFAULT_DIR, JSON_NAME
from protocol.model.structure import MEASURE_KEYS, NODES


def test_committed_files_are_what_the_writer_writes(model):
    assert (DEFAULT_DIR / BIF_NAME).read_text() == model.bif_text()
    assert json.loads((DEFAULT_DIR / JSON_NAME).read_text()) == model.json_object()


def test_every_fap_measure_is_a_node(model):
    assert model.measure_keys == MEASURE_KEYS and len(MEASURE_KEYS) == 33
    assert {"FAP41", "FAP42", "FAP5_", "FAP31_"} <= set(NODES)
    assert NODES["FAP3"].parents == ("AU25", "AU26", "AU27")


def test_fingerprint_stable_and_sensitive(model, tmp_path):
    fp = model.fingerprint
    assert isinstance(fp, bytes) and len(fp) == 32
    model.save(tmp_path)
    again = ExpressionModel.load(tmp_path)
    assert again.fingerprint == fp == load_default_model().fingerprint
    # Re-indenting the JSON does not change the identity ...
    js = tmp_path / JSON_NAME
    js.write_text(json.dumps(json.loads(js.read_text()), indent=4))
    assert ExpressionModel.load(tmp_path).fingerprint == fp
    # ... but any number does: a CPT entry, a threshold, the transition.
    cpts = {n: np.array(t) for n, t in model.cpts.items()}
    cpts["FAP59"][3] = [0.2, 0.3, 0.5]
    assert model.replace(cpts=cpts).fingerprint != fp
    th = dict(zip(MEASURE_KEYS, map(tuple, model.thresholds)))
    th["3"] = (th["3"][0] + 1.0, th["3"][1] + 1.0)
    assert model.replace(thresholds=th).fingerprint != fp
    assert model.replace(stay=0.5).fingerprint != fp


def test_discretize_levels_and_missing(model):
    t1, t2 = model.thresholds[MEASURE_KEYS.index("59")]
    u1, u2 = model.thresholds[MEASURE_KEYS.index("60")]
    lv = model.discretize({"59": t1 - 1e-6, "60": u2, "53": None, "54": float("nan"), "3": (t1 + t2) / 2})
    j = MEASURE_KEYS.index
    assert lv[j("59")] == 0 and lv[j("60")] == 2 and lv[j("53")] == -1 and lv[j("54")] == -1
    assert lv[j("41")] == -1  # absent keys are unobserved, never "low"
    assert lv.shape == (33,)


def test_bad_input_one_line_errors(model, tmp_path):
    with pytest.raises(ValueError, match="unknown FAP measure"):
        model.discretize({"99": 1.0})
    with pytest.raises(ValueError, match="not a number"):
        model.discretize({"3": "wide"})
    with pytest.raises(ModelError, match="cannot read model"):
        ExpressionModel.load(tmp_path)
    model.save(tmp_path)
    (tmp_path / BIF_NAME).write_text((tmp_path / BIF_NAME).read_text().replace("probability ( FAP3", "probability ( FAPX"))
    with pytest.raises(ModelError):
        ExpressionModel.load(tmp_path)


def test_structural_zero_broken_is_refused(model):
    cpts = {n: np.array(t) for n, t in model.cpts.items()}
    cpts["H6"][0] = [0.9, 0.1]  # AU node active while its group is off
    broken = model.replace(cpts=cpts)
    with pytest.raises(StructureError, match="H6"):
        broken.compiled


def test_evidence_weight_round_trip_default_and_bounds(model, tmp_path):
    w = model.replace(evidence_weight=0.3)
    assert w.fingerprint != model.replace(evidence_weight=0.6).fingerprint
    w.save(tmp_path)
    assert ExpressionModel.load(tmp_path).evidence_weight == 0.3
    js = tmp_path / JSON_NAME
    meta = json.loads(js.read_text())
    del meta["evidence"]  # a file written before the weight existed: the plain posterior
    js.write_text(json.dumps(meta))
    assert ExpressionModel.load(tmp_path).evidence_weight == 1.0
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ModelError, match="evidence weight"):
            model.replace(evidence_weight=bad)
