"""lab.model.trials: the variants change what they say and nothing else."""

import numpy as np

from lab.model.trials import VARIANTS
from protocol.model.structure import GENERIC_FAP_NODES


def test_the_variants_read_generic_stills_without_their_direct_reading_and_keep_the_rest(model):
    assert model.generic_direct_reading is not None  # the committed model reads them so
    for name, variant in VARIANTS.items():
        got = variant(lambda own, generic: model)([], [])
        assert got.generic_direct_reading is None, name
        assert got.direct_reading is model.direct_reading and got.own_estimate.blendshapes == model.own_estimate.blendshapes
    alone = VARIANTS["generic-bn-alone"](lambda own, generic: model)([], [])
    assert all(np.array_equal(alone.cpts[n], model.cpts[n]) for n in model.cpts)
    flat = VARIANTS["own-estimate-alone"](lambda own, generic: model)([], [])
    assert all(np.ptp(flat.cpts[n], axis=1).max() < 1e-6 for n in GENERIC_FAP_NODES)  # uniform, as quantised
