"""The build's still weights: temperature scaling of held-out stills, calm photos included."""

import numpy as np

from lab.model.build import held_out_weights
from lab.model.data import FapTable
from lab.model.evaluate import WEIGHTS
from protocol.vocabulary import EXPRESSIONS
from tests.model.test_dynamics import apex_values


def _photos(model, rng, calm_face: str | None, people=10):
    """Per person: each expression's apex with noise, and (if `calm_face`) a photo labelled
    neutral that shows that expression's apex - a calm face the model reads as sure."""
    rows, labels, who = [], [], []
    for p in range(people):
        for e in EXPRESSIONS:
            rows.append(apex_values(model, e) * rng.uniform(0.6, 1.2))
            labels.append(e)
            who.append(f"s:{p}")
        if calm_face:
            rows.append(apex_values(model, calm_face))
            labels.append("neutral")
            who.append(f"s:{p}")
    return FapTable(np.array(rows), labels, who, [f"x{i}" for i in range(len(rows))])


def test_calm_photos_that_read_sure_lower_the_still_weight(model):
    def fit(own, generic):  # the recipe's stand-in: the committed model, whatever the folds hold
        return model.replace(direct_reading=None, generic_direct_reading=None)  # the still weights alone (the pairs: below)

    rng = np.random.default_rng(5)
    plain = _photos(model, rng, None)
    (w_own, _, why_own), (w_gen, b_gen, _) = held_out_weights(plain, plain, fit)
    rng = np.random.default_rng(5)
    with_calm = _photos(model, rng, "disgust")  # its apex reads sure by both readings
    (w_own_calm, _, why_calm), (w_gen_calm, _, _) = held_out_weights(with_calm, with_calm, fit)
    assert {w_own, w_gen, w_own_calm, w_gen_calm} <= set(WEIGHTS.tolist())
    assert w_own_calm < w_own and w_gen_calm < w_gen and b_gen is None
    assert "60 expression photos, the uniform on 0 calm" in why_own
    assert "60 expression photos, the uniform on 10 calm" in why_calm


def test_a_model_with_a_direct_reading_gets_its_exponent_with_the_still_weight(model):
    from lab.model.build import with_still_weights
    from lab.model.direct_reading import learn_direct_reading

    rng = np.random.default_rng(6)
    photos = _photos(model, rng, "disgust")
    reading = learn_direct_reading(photos)

    def fit(own, generic):
        return model.replace(direct_reading=reading)

    own_weights, generic_weights = held_out_weights(photos, None, fit)
    a, b, why = own_weights
    assert generic_weights is None and a in WEIGHTS.tolist() and b is not None and "exponent" in why
    shipped = with_still_weights(fit(photos, None), own_weights, None)
    assert shipped.evidence_weight == a and shipped.direct_reading.exponent == b
    assert shipped.generic_evidence_weight == model.generic_evidence_weight


def test_generic_stills_with_a_calm_reading_get_their_pair_fitted_through_the_gate(model, rng):
    from lab.model.build import with_still_weights
    from lab.model.direct_reading import learn_generic_direct_reading
    from tests.lab.model.test_direct_reading_learning import _generic_photos

    photos = _generic_photos(rng)
    reading = learn_generic_direct_reading(photos)

    def fit(own, generic):
        return model.replace(generic_direct_reading=reading)

    own_weights, generic_weights = held_out_weights(photos, photos, fit)
    a, b, why = generic_weights
    assert a in WEIGHTS.tolist() and b is not None and b > 0 and "gated by its calm probability" in why
    assert "gated" not in own_weights[2]
    shipped = with_still_weights(fit(photos, photos), own_weights, generic_weights)
    assert shipped.generic_evidence_weight == a and shipped.generic_direct_reading.exponent == b
