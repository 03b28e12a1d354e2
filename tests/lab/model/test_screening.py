"""The screening's distances are the analyzer's measures (so a screened candidate means what a new
measure would mean in `analyzer.faps`)."""

import numpy as np

from analyzer.faps import FapExtractor
from analyzer.fapu import generic_neutral
from lab.model.screening import committed
from protocol.facs import MEASURED_KEYS


def test_committed_distances_equal_the_analyzers_measures(rng):
    neutral = generic_neutral()
    points = neutral.points + rng.normal(0.0, 0.05, (5, *neutral.points.shape))
    keys = sorted(neutral.fapus)
    z = {"points": points, "neutral": np.repeat(neutral.points[None], 5, axis=0), "fapu_keys": np.array(keys),
         "fapus": np.array([[neutral.fapus[k] for k in keys]] * 5)}
    extractor = FapExtractor(neutral)
    analyzer = np.stack([extractor.values(p) for p in points])
    base = [j for j, k in enumerate(MEASURED_KEYS) if not k.endswith("_")]
    assert extractor.keys == MEASURED_KEYS and np.allclose(committed(z), analyzer[:, base])
