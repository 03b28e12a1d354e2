"""Learning the transition and the synthesis gains (lab.model.dynamics) on sequences whose truth is known."""

import csv

import numpy as np
import pytest

from lab.model.dynamics import (
    filter_output,
    fit_dynamics,
    fit_synthesis_gains,
    fit_transition,
    kl_loss,
    progress,
    score_sequence,
)
from lab.model.data import DataError
from lab.model.sequences import Sequence, read_sequence_labels, read_sequences, read_session_blendshapes
from protocol.model import FapSynthesizer
from protocol.model.structure import MEASURE_KEYS
from protocol.vocabulary import EXPRESSIONS
from tests.model.test_dynamics import apex_values

UNMEASURED = [MEASURE_KEYS.index("41"), MEASURE_KEYS.index("42")]


def onset(model, expression, n=24, hold=6, name=None, subject="S1"):
    """Neutral for 4 frames, a linear onset, the apex held: a CK+-like sequence at 30 fps."""
    ramp = np.concatenate([np.zeros(4), np.linspace(0, 1, n - 4 - hold), np.ones(hold)])
    values = ramp[:, None] * apex_values(model, expression)[None, :]
    values[:, UNMEASURED] = np.nan
    return Sequence(name or expression, subject, expression, values, np.arange(n) / 30.0), ramp


def test_progress_is_the_way_from_onset_to_apex(model):
    seq, ramp = onset(model, "surprise")
    np.testing.assert_allclose(progress(seq), ramp, atol=1e-12)
    still = Sequence("x", "S", "anger", np.zeros((5, len(MEASURE_KEYS))), np.arange(5) / 30)
    assert np.all(progress(still) == 0)


def test_fitted_transition_lowers_the_loss_and_lets_p_rise_with_the_face(model):
    seqs = [onset(model, e, name=e)[0] for e in EXPRESSIONS]
    start = model.replace(stay=0.98, frame_evidence_weight=0.9)  # sticky and overconfident
    before = kl_loss(start, seqs, start.transition)
    fitted, loss = fit_transition(start, seqs)
    assert loss < 0.8 * before
    assert 0.0 <= fitted.stay < 0.98 and 0.0 < fitted.evidence_weight <= 1.0
    m = start.replace(stay=fitted.stay, frame_evidence_weight=fitted.evidence_weight)
    for seq in seqs:
        s = score_sequence(m, seq)
        assert s.first_max < 0.2 and s.rise_tau > 0.5  # starts near uniform, rises with the face


def test_the_search_finds_the_deeper_of_two_basins_wherever_a_local_search_would_start():
    from scipy.optimize import minimize

    from lab.model.dynamics import grid_then_local

    def loss(u):  # a wide shallow basin at (2, 2), a narrow deeper one at (-2, -1)
        u = np.asarray(u)
        return -0.5 * np.exp(-np.sum((u - 2.0) ** 2) / 4.0) - np.exp(-np.sum((u - [-2.0, -1.0]) ** 2) / 0.5)

    assert np.allclose(minimize(loss, [1.5, 1.5], method="Nelder-Mead").x, 2.0, atol=0.05)  # the trap
    grid = [(a, b) for a in np.linspace(-3, 3, 7) for b in np.linspace(-3, 3, 7)]
    u, value = grid_then_local(loss, grid)
    assert np.allclose(u, [-2.0, -1.0], atol=0.01) and value == pytest.approx(loss([-2.0, -1.0]), abs=1e-6)


def test_gains_are_recovered_from_pairs_made_with_them(model, rng):
    base = model.replace(synthesis_gain=None)
    synth = FapSynthesizer(base)
    truth = {k: float(50 + 10 * i) for i, k in enumerate(MEASURE_KEYS)}
    p = rng.dirichlet(np.full(6, 0.5), 400)
    rise = p @ synth.apex - synth.neutral
    x = np.full((len(p), len(MEASURE_KEYS)), np.nan)
    for j, k in enumerate(MEASURE_KEYS):
        if k.endswith("_") or k in ("41", "42"):
            continue
        value = truth[k] * rise[:, j]
        if f"{k}_" in MEASURE_KEYS:
            value -= truth[f"{k}_"] * rise[:, MEASURE_KEYS.index(f"{k}_")]
        x[:, j] = value + rng.normal(0, 0.01, len(p))
        if f"{k}_" in MEASURE_KEYS:
            x[:, MEASURE_KEYS.index(f"{k}_")] = -x[:, j]
    gains, kept = fit_synthesis_gains(base, [(p, x)])
    assert set(kept) == {"41", "42"}
    assert gains["41"] == pytest.approx(synth.gain[MEASURE_KEYS.index("41")])  # the paper's calibration
    for k in ("59", "59_", "31", "31_", "3"):
        j = MEASURE_KEYS.index(k)
        if np.ptp(rise[:, j]) > 1e-3:
            assert gains[k] == pytest.approx(truth[k], rel=0.05), k


def test_fit_dynamics_writes_both_and_says_how(model):
    seqs = [onset(model, e, name=e, subject=f"S{i % 2}")[0] for i, e in enumerate(EXPRESSIONS)]
    fitted = fit_dynamics(model, seqs).model
    assert fitted.synthesis_gain is not None and fitted.transition.evidence_weight is not None
    assert "lab.model.dynamics" in fitted.provenance["transition"] and "6 sequences of 2 subjects" in fitted.provenance["synthesis"]
    p = filter_output(fitted, seqs[0])
    assert p.shape == (len(seqs[0].values), 6)


def _labels_tsv(tmp_path, frame_order=(1, 2, 3), extra=()):
    """A labels TSV of one happiness sequence S1_001 of three frames (listed in `frame_order`)."""
    (tmp_path / "img" / "S1" / "001").mkdir(parents=True)
    with open(tmp_path / "labels.tsv", "w", newline="") as f:
        w = csv.writer(f, delimiter="\t")
        w.writerow(["path", "subject", "label", "sequence", "frame_index", "n_frames"])
        for i in frame_order:
            w.writerow([f"img/S1/001/f{i}.png", "S1", "happiness", "S1_001", i, 3])
        w.writerows(extra)


def test_sequences_read_back_in_step_with_time(tmp_path):
    _labels_tsv(tmp_path, (2, 1, 3), [["img/S1/002/f1.png", "S1", "contempt", "S1_002", 1, 1]])  # not one of the six
    specs = read_sequence_labels(tmp_path / "labels.tsv")
    assert [s.name for s in specs] == ["S1_001"] and [p.name for p in specs[0].frames] == ["f1.png", "f2.png", "f3.png"]
    from analyzer.outputs import csv_columns

    cols = csv_columns()
    with open(tmp_path / "S1_001-abc.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for t, ok in enumerate((1, 0, 1)):
            w.writerow({c: "" for c in cols} | {"frame": t, "timestamp_s": f"{t / 30:.4f}", "success": ok,
                                                 "fap_59": "120.5" if ok else ""})
    (seq,) = read_sequences([tmp_path / "S1_001-abc.csv"], tmp_path / "labels.tsv")
    assert seq.label == "happiness" and seq.values.shape == (3, len(MEASURE_KEYS))
    assert np.isnan(seq.values[1]).all() and seq.values[2, MEASURE_KEYS.index("59")] == 120.5
    np.testing.assert_allclose(seq.timestamps_s, [0, 1 / 30, 2 / 30], atol=1e-4)


def test_a_generic_sequence_is_read_with_its_blendshapes_and_filtered_by_the_double_reading(tmp_path, model):
    from analyzer.outputs import csv_columns
    from analyzer.tracker import BLENDSHAPE_NAMES
    from protocol.model.dbn import ExpressionFilter

    _labels_tsv(tmp_path)
    cols = csv_columns(blendshapes=True)
    smile = {f"bs_{n}": "0.9" for n in ("mouthSmileLeft", "mouthSmileRight", "cheekSquintLeft", "cheekSquintRight")}
    with open(tmp_path / "S1_001-abc.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for t, ok in enumerate((1, 0, 1)):
            row = {c: "" for c in cols} | {"frame": t, "timestamp_s": f"{t / 30:.4f}", "success": ok}
            if ok:
                row |= {"fap_59": "80", "fap_60": "80"} | {f"bs_{n}": "0.05" for n in BLENDSHAPE_NAMES} | smile
            w.writerow(row)
    (seq,) = read_sequences([tmp_path / "S1_001-abc.csv"], tmp_path / "labels.tsv", evidence="generic")
    assert seq.evidence == "generic" and seq.blendshapes.shape == (3, len(BLENDSHAPE_NAMES))
    assert np.isnan(seq.blendshapes[1]).all() and seq.blendshapes[0, BLENDSHAPE_NAMES.index("mouthSmileLeft")] == 0.9
    p = filter_output(model, seq)
    by_hand = ExpressionFilter(model)
    columns = [BLENDSHAPE_NAMES.index(n) for n in model.own_estimate.blendshapes]
    for i, row in enumerate(seq.values):
        face = None if np.isnan(row).all() else {k: None if np.isnan(v) else v for k, v in zip(MEASURE_KEYS, row)}
        np.testing.assert_allclose(p[i], by_hand.update(face, seq.timestamps_s[i], "generic", seq.blendshapes[i, columns]))
    without = filter_output(model, Sequence(seq.name, seq.subject, seq.label, seq.values, seq.timestamps_s, "generic"))
    assert not np.allclose(p[0], without[0])  # the blendshapes are read
    with pytest.raises(DataError, match="blendshape"):
        read_session_blendshapes(_without_blendshapes(tmp_path))


def _without_blendshapes(tmp_path):
    from analyzer.outputs import csv_columns

    path = tmp_path / "plain.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=csv_columns())
        w.writeheader()
        w.writerow({c: "" for c in csv_columns()} | {"frame": 0, "timestamp_s": "0", "success": 1})
    return path
