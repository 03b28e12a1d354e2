"""The learner recovers parameters from data sampled from a known model; the CLI round trip."""

import csv

import numpy as np

from protocol.facs import MEASURES
from protocol.model import ExpressionModel
from lab.model.learn import estimate_thresholds, fit_cpts, main as learn_main
from lab.model.data import read_fap_csv
from lab.model.sampling import levels_to_values, sample_levels
from protocol.model.structure import MEASURE_KEYS, NODES
from protocol.vocabulary import EXPRESSIONS


def perturbed(model, rng):
    cpts = {n: np.array(t) for n, t in model.cpts.items()}
    for name, node in NODES.items():
        if node.role == "fap":
            cpts[name] = cpts[name] * rng.uniform(0.5, 1.5, cpts[name].shape)
        elif node.role == "au":
            cpts[name][1] = [0.3, 0.7] if node.primary else [0.7, 0.3]
    return model.replace(cpts=cpts)


def test_em_recovers_what_the_data_identifies(model, rng):
    truth = perturbed(model, rng)
    theta = rng.integers(0, 6, 3000)  # 500 faces per expression: sampling error of a cell ~0.02
    levels = sample_levels(truth, theta, rng)
    fitted, history = fit_cpts(levels, theta, model, iterations=25, strength=4.0)  # light smoothing
    assert all(b >= a - 1e-6 for a, b in zip(history, history[1:]))  # EM never decreases the likelihood
    # P(FAP levels | Theta) is what labelled FAP data pins down.
    err_prior = np.abs(model.compiled.fap_given_theta - truth.compiled.fap_given_theta).max()
    err_fit = np.abs(fitted.compiled.fap_given_theta - truth.compiled.fap_given_theta).max()
    # The sample's own level frequencies per (Theta, FAP): what a structure-free estimate gets
    # (its worst cell of the 594 is a few sampling s.d. off); EM with the true structure does as well.
    freq = np.stack([np.stack([(levels[theta == t] == lv).mean(axis=0) for lv in range(3)], axis=1)
                     for t in range(6)])
    err_freq = np.abs(freq - truth.compiled.fap_given_theta).max()
    assert err_fit < 0.5 * err_prior and err_fit <= 1.05 * err_freq
    # The leak row (no AU acting) of a FAP seen in every frame is recovered directly.
    j = MEASURE_KEYS.index("61")
    assert np.abs(fitted.cpts["FAP61"][0] - truth.cpts["FAP61"][0]).max() < 0.05
    fitted.compiled  # structural zeros survive learning (the fast filter accepts it)


def test_thresholds_from_statistics(model, rng):
    theta = rng.integers(0, 6, 600)
    values = levels_to_values(model, sample_levels(model, theta, rng), rng)
    from lab.model.data import FapTable
    data = FapTable(values, [EXPRESSIONS[t] for t in theta], [None] * 600, [""] * 600)
    th, n = estimate_thresholds(data, model)
    measured = [k for k in MEASURE_KEYS if MEASURES[k].measured]
    assert n == len(measured)  # every measured FAP, incl. 3 and 5_ that all expressions code
    assert all(0 < th[k][0] < th[k][1] for k in measured)
    j41 = MEASURE_KEYS.index("41")
    assert th["41"] == tuple(model.thresholds[j41])  # never measured: prior kept


def test_cli_round_trip(model, rng, tmp_path):
    theta = rng.integers(0, 6, 240)
    values = levels_to_values(model, sample_levels(model, theta, rng), rng)
    path = tmp_path / "faps.csv"
    keys = [k for k in MEASURE_KEYS if MEASURES[k].measured]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["source", "success", "label"] + [MEASURES[k].column for k in keys])
        for i, (t, v) in enumerate(zip(theta, values)):
            w.writerow([f"img{i}.jpg", 1, EXPRESSIONS[t]] + [f"{v[MEASURE_KEYS.index(k)]:.3f}" for k in keys])
        w.writerow(["broken.jpg", 0, "happiness"] + [""] * len(keys))  # failed rows are skipped
    assert len(read_fap_csv([path], label_column="label")) == 240
    assert learn_main(["--csv", str(path), "--label-column", "label", "--out", str(tmp_path / "m"),
                       "--iterations", "3"]) == 0
    learned = ExpressionModel.load(tmp_path / "m")
    assert learned.fingerprint != model.fingerprint
    assert "faps.csv" in learned.provenance["thresholds"]
    assert learn_main(["--csv", str(tmp_path / "nope.csv"), "--label-column", "label", "--out", str(tmp_path)]) == 2


def test_evidence_weight_undoes_overconfidence(rng):
    from lab.model.evaluate import fit_evidence_weight
    p = rng.dirichlet(np.ones(6) * 0.7, size=4000)
    y = np.array([rng.choice(6, p=row) for row in p])
    calibrated_w, _, _ = fit_evidence_weight(y, p)
    assert calibrated_w >= 0.9  # already calibrated: (nearly) no tempering
    over = p ** 3 / (p ** 3).sum(axis=1, keepdims=True)  # three times too confident
    w, at_w, at_1 = fit_evidence_weight(y, over)
    assert abs(w - 1 / 3) <= 0.08 and at_w > at_1


def test_confident_calm_photos_lower_the_evidence_weight(rng):
    """Calm photos are scored against the uniform: where they read sure of an expression, the
    weight that serves every photo is lower than the expression photos alone would set."""
    from lab.model.evaluate import fit_evidence_weight, log_tempered
    p = rng.dirichlet(np.ones(6) * 0.7, size=2000)
    y = np.array([rng.choice(6, p=row) for row in p])
    alone, _, _ = fit_evidence_weight(y, p)
    assert fit_evidence_weight(y, p, np.zeros((0, 6)))[0] == alone
    calm = rng.dirichlet(np.ones(6) * 0.3, size=1000)  # peaked: calm faces read as expressions
    w, at_w, at_1 = fit_evidence_weight(y, p, calm)
    assert w < alone and at_w > at_1
    tempered = np.exp(log_tempered(calm, w))
    assert tempered.max(axis=1).mean() < calm.max(axis=1).mean()
    assert np.allclose(tempered.sum(axis=1), 1.0)


def test_thresholds_separate_the_expression_that_moves_the_fap(model, rng):
    from lab.model.data import FapTable
    from lab.model.learn import MIN_CUT
    n = 600
    theta = rng.integers(0, 6, n)
    values = rng.normal(0.0, 3.0, (n, len(MEASURE_KEYS)))
    j = MEASURE_KEYS.index("59")
    h = theta == EXPRESSIONS.index("happiness")
    values[h, j] = rng.normal(100.0, 20.0, h.sum())  # only happiness raises the lip corners
    data = FapTable(values, [EXPRESSIONS[t] for t in theta], [None] * n, [""] * n)
    th, _ = estimate_thresholds(data, model)
    assert 5.0 < th["59"][0] < 60.0  # between the still faces and the smiles
    assert all(th[k][0] >= MIN_CUT for k in MEASURE_KEYS if MEASURES[k].measured)  # 0 (neutral) stays low
