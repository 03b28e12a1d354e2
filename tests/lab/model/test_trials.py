"""lab.model.trials: the variants change what they say and nothing else."""

import numpy as np

from lab.model.trials import VARIANTS
from protocol.model.structure import GENERIC_FAP_NODES


def test_the_variants_read_generic_stills_without_their_direct_reading_and_keep_the_rest(model):
    assert model.generic_direct_reading is not None  # the committed model reads them so
    for name in ("own-estimate-alone", "own-estimate-hard", "generic-bn-alone"):
        got = VARIANTS[name](lambda own, generic: model)([], [])
        assert got.generic_direct_reading is None, name
        assert got.direct_reading is model.direct_reading and got.own_estimate.blendshapes == model.own_estimate.blendshapes
    alone = VARIANTS["generic-bn-alone"](lambda own, generic: model)([], [])
    assert all(np.array_equal(alone.cpts[n], model.cpts[n]) for n in model.cpts)
    flat = VARIANTS["own-estimate-alone"](lambda own, generic: model)([], [])
    assert all(np.ptp(flat.cpts[n], axis=1).max() < 1e-6 for n in GENERIC_FAP_NODES)  # uniform, as quantised


def test_generic_extras_gives_the_generic_reading_the_extra_measures_and_keeps_the_rest(model, rng):
    from analyzer.tracker import BLENDSHAPE_NAMES
    from lab.model.data import FapTable
    from protocol.facs import EXTRA_KEYS
    from protocol.model.structure import MEASURE_KEYS
    from protocol.vocabulary import EXPRESSIONS

    n = 60
    labels = [EXPRESSIONS[i % 6] if i % 7 else "neutral" for i in range(n)]
    photos = FapTable(rng.normal(0, 10.0, (n, len(MEASURE_KEYS))), labels, [f"p{i % 5}" for i in range(n)],
                      [f"x{i}.jpg" for i in range(n)], None, rng.uniform(0, 1, (n, len(BLENDSHAPE_NAMES))),
                      rng.normal(0, 10.0, (n, len(EXTRA_KEYS))))
    variant = VARIANTS["generic-extras"](lambda own, generic: model)
    got = variant([photos], [photos])
    assert got.generic_direct_reading.extras == EXTRA_KEYS and got.generic_direct_reading.reads_calm
    assert got.generic_direct_reading.blendshapes == model.generic_direct_reading.blendshapes
    assert got.direct_reading is model.direct_reading
    assert variant([photos], []) is model  # no generic photos (an own row): nothing to read them
