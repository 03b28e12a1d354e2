"""``python -m lab.bench.model``: median per-frame DBN update and synthesis times."""

from __future__ import annotations

import time

import numpy as np

from protocol.model import ExpressionFilter, FapSynthesizer, load_default_model
from lab.model.sampling import levels_to_values, sample_levels


def _median_us(fn, items) -> float:
    times = []
    for x in items:
        t0 = time.perf_counter()
        fn(x)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


def main() -> None:
    model = load_default_model()
    rng = np.random.default_rng(0)
    theta = rng.integers(0, 6, 3000)
    values = levels_to_values(model, sample_levels(model, theta, rng), rng)
    values[rng.random(values.shape) < 0.1] = np.nan  # some missing FAPs
    frames = [{k: (None if np.isnan(v) else float(v)) for k, v in zip(model.measure_keys, row)} for row in values]
    f = ExpressionFilter(model)
    for fr in frames[:200]:
        f.update(fr)
    dbn = _median_us(f.update, frames)
    dbn_levels = _median_us(f.update_levels, model.discretize_array(values))
    # FAPs measured against the generic face: the same update on the generic FAP nodes
    dbn_generic = _median_us(lambda fr: f.update(fr, None, "generic"), frames)
    # ... and read a second time with the landmarker's blendshapes (`protocol.model.own_estimate`)
    both = None
    if model.own_estimate is not None:
        shapes = rng.uniform(0, 1, (len(frames), len(model.own_estimate.blendshapes)))
        both = _median_us(lambda i: f.update(frames[i], None, "generic", shapes[i]), range(len(frames)))
    s = FapSynthesizer(model)
    ps = rng.dirichlet(np.ones(6), size=3000)
    fap = _median_us(s.fap_values, ps)
    amp = _median_us(s.amplitudes, ps)
    t0 = time.perf_counter()
    s.fap_values_many(ps)
    many = (time.perf_counter() - t0) / len(ps) * 1e6
    print(f"DBN update (dict of FAPU values -> P(Theta)), median: {dbn:.1f} us  (budget 1000 us)")
    print(f"DBN update (pre-discretized levels), median:        {dbn_levels:.1f} us")
    print(f"DBN update, generic-neutral FAPs (GFAP nodes), median: {dbn_generic:.1f} us  (budget 1000 us)")
    if both is not None:
        print(f"DBN update, generic FAPs + blendshapes (both readings), median: {both:.1f} us  (budget 1000 us)")
    print(f"synthesis fap_values(p), median:                     {fap:.1f} us  (budget 100 us)")
    print(f"synthesis amplitudes(p), median:                     {amp:.1f} us")
    print(f"synthesis fap_values_many, per frame (3000 frames):  {many:.2f} us")


if __name__ == "__main__":
    main()
