"""The set weights give each set the total the screening says."""

import numpy as np

from lab.model.set_weight_screening import set_weights


def test_each_sets_total_is_its_size_to_the_power_and_the_mean_weight_is_one():
    sizes = [500, 150, 50]
    for power in (1.0, 0.5, 0.0):
        w = set_weights(sizes, power)
        totals = np.array([part.sum() for part in np.split(w, np.cumsum(sizes)[:-1])])
        np.testing.assert_allclose(totals / totals.sum(), np.power(sizes, power) / np.sum(np.power(sizes, power)))
        assert len(w) == sum(sizes) and abs(w.mean() - 1.0) < 1e-12
    assert np.allclose(set_weights(sizes, 1.0), 1.0)
