"""The residual layer's learned part: both ends agree on what the components mean, the basis
travels in the model files under the fingerprint, and without it the direct channels still work."""

from __future__ import annotations

import json

import numpy as np
import pytest

from protocol.model import FapSynthesizer, ModelError, load_default_model
from protocol.model.model import RESIDUAL_NAME, ExpressionModel
from protocol.model.residual import ResidualBasis, ResidualError, apply_residual
from protocol.residual import Residual, layout_channels

CHANNELS = layout_channels(1)
DIRECT = [c for c in CHANNELS if c.faps]
FAPS = (4, 5, 31, 32, 59, 60)


def toy_basis(**changes) -> ResidualBasis:
    rng = np.random.default_rng(3)
    w, _ = np.linalg.qr(rng.normal(size=(len(FAPS), 2)))
    args = dict(layout=1, faps=FAPS, mean=rng.normal(0, 20, len(FAPS)), scale=rng.uniform(20, 80, len(FAPS)),
                gain=rng.normal(0, 0.1, (len(FAPS), len(DIRECT))), components=w, component_scale=[2.0, 1.5])
    args.update(changes)
    return ResidualBasis(**args)


REBUILT = {n: 10.0 * i for i, n in enumerate((3, 4, 5, 19, 20, 31, 32, 41, 59, 60))}


def test_what_the_analyzer_sends_the_synthesizer_rebuilds_for_a_face_in_the_basis_span():
    basis = toy_basis()
    direct_values = [500.0, 1016.0, 0.0, 6400.0, -2048.0]
    direct = basis.direct_values(direct_values, REBUILT)
    coords = np.array([1.5, -0.75])  # channel units (multiples of component_scale)
    face = basis.predict(REBUILT, direct) + basis.scale * (basis.components @ (coords * basis.component_scale))
    measured = dict(zip(FAPS, face.tolist()))
    sent = basis.coordinates(measured, REBUILT, direct)
    assert np.allclose(sent, coords)
    got = basis.apply(REBUILT, [*direct_values, *sent])
    assert [got[n] for n in FAPS] == pytest.approx(face.tolist())
    assert got[3] == 500.0 and got[19] == 1016.0 and got[23] == got[24] == 6400.0 and got[25] == got[26] == -2048.0
    assert got[41] == REBUILT[41]  # what the layer does not touch stays the expression model's


def test_a_side_turned_away_still_gives_coordinates_and_too_few_faps_give_none():
    basis = toy_basis()
    direct = basis.direct_values([None] * 5, REBUILT)
    assert direct.tolist() == [REBUILT[3], REBUILT[19], REBUILT[20], 0.0, 0.0]  # the model's own, 0 for gaze
    face = basis.predict(REBUILT, direct) + basis.scale * (basis.components @ np.array([2.0, 1.0]))
    half = {n: v for n, v in zip(FAPS, face) if n in (4, 5, 31, 59)}  # the right side's 32, 60 missing
    assert np.allclose(basis.coordinates(half, REBUILT, direct), [2.0 / 2.0, 1.0 / 1.5])
    assert basis.coordinates({4: 1.0, 5: 2.0, 31: 3.0}, REBUILT, direct) == (None, None)
    lost = basis.apply(REBUILT, [None] * 7)  # everything missing: the prediction alone
    assert [lost[n] for n in FAPS] == pytest.approx(basis.predict(REBUILT, direct).tolist())


def test_without_a_basis_only_the_direct_channels_apply():
    residual = Residual.from_values(1, [700.0, None, 512.0, 1280.0, None, 3.0, -3.0])
    got = apply_residual(REBUILT, residual, None)
    assert got[3] == 700.0 and got[19] == REBUILT[19] and got[20] == 512.0
    assert got[23] == got[24] == 1280.0 and 25 not in got
    assert {n: got[n] for n in REBUILT if n not in (3, 20)} == {n: v for n, v in REBUILT.items() if n not in (3, 20)}


def test_the_basis_file_round_trips_and_is_checked():
    basis = toy_basis()
    again = ResidualBasis.from_json(json.loads(json.dumps(basis.json_object())))
    assert again.canonical_json() == basis.canonical_json()
    for bad in (dict(faps=(3,) + FAPS[1:]),  # FAP 3 is the jaw channel's
                dict(component_scale=[2.0]), dict(scale=np.zeros(len(FAPS)))):
        with pytest.raises(ResidualError):
            toy_basis(**bad)
    obj = basis.json_object()
    obj["direct"] = obj["direct"][::-1]
    with pytest.raises(ResidualError, match="do not match layout"):
        ResidualBasis.from_json(obj)


def test_the_fingerprint_covers_the_basis_and_a_model_without_one_keeps_its_own(tmp_path):
    committed = load_default_model()
    plain = committed.replace(residual=None)
    with_toy = plain.replace(residual=toy_basis())
    assert len({plain.fingerprint, with_toy.fingerprint, committed.fingerprint}) == 3
    with_toy.save(tmp_path)
    loaded = ExpressionModel.load(tmp_path)
    assert loaded.fingerprint == with_toy.fingerprint and loaded.residual.faps == FAPS
    (tmp_path / RESIDUAL_NAME).unlink()
    assert ExpressionModel.load(tmp_path).fingerprint == plain.fingerprint
    (tmp_path / RESIDUAL_NAME).write_text("{\"format\": \"something else\"}")
    with pytest.raises(ModelError, match="residual"):
        ExpressionModel.load(tmp_path)


def test_the_committed_basis_corrects_every_other_measured_fap_with_the_layout_s_components():
    basis = load_default_model().residual
    assert basis is not None and basis.layout == 1
    carried = {n for c in DIRECT for n in c.faps}
    synth = FapSynthesizer(load_default_model())
    assert set(basis.faps) == set(synth.fap_numbers) - carried - {41, 42}  # the cheeks are never measured
    assert basis.components.shape == (len(basis.faps), sum(1 for c in CHANNELS if not c.faps))
    assert np.allclose(basis.components.T @ basis.components, np.eye(2), atol=1e-9)
