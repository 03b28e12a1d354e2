"""lab.model.calm_gate (research): each variant reads what it says, on the same held-out rows."""

import numpy as np

from lab.model.calm_gate import readings
from tests.lab.model.test_direct_reading_learning import _generic_photos


def test_each_variant_pairs_the_bns_reading_with_its_evidence_and_gate(model, rng):
    from analyzer.tracker import BLENDSHAPE_NAMES

    train, test = _generic_photos(rng), _generic_photos(rng, people=("e",))
    for t in (train, test):  # MediaPipe's "_neutral" score: high on the calm faces
        t.blendshapes[:, BLENDSHAPE_NAMES.index("_neutral")] = np.where(t.calm_mask(), 0.9, 0.1)
    r = readings(model, train, test)
    p = r["the BN's readings alone"][0]
    assert all(np.array_equal(v[0], p) for v in r.values())  # one BN reading under every variant
    assert r["the BN's readings alone"][1:] == (None, None) and r["six-class reading, ungated"][2] is None
    shipped_gate = r["seven-class reading (shipped)"][2]
    assert r["six-class reading, gated by the seven-class P(calm)"][2] is shipped_gate
    shapes = test.blendshape_columns(model.own_estimate.blendshapes)
    np.testing.assert_array_equal(shipped_gate, model.generic_direct_reading.calm_probability(test.values, shapes))
    neutral_gate = r["seven-class reading, its gate also reading _neutral"][2]  # learned on `train`
    assert neutral_gate[test.calm_mask()].min() > 0.5 > neutral_gate[test.theta_index() >= 0].max()
    np.testing.assert_allclose(r["six-class reading, ungated"][1].sum(axis=1), 1.0)
