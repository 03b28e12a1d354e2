"""The MPEG-4 baselines decode what they should, and cost what their bytes say."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lab.evaluation import dct, pca, predictive
from lab.evaluation.coding import rms_error
from lab.evaluation.fap_sequence import (
    CODED_FAPS,
    QUANT_STEPS,
    faps_from_measures,
    measures_from_faps,
)
from protocol.facs import MEASURED_KEYS

N = len(CODED_FAPS)


def _smooth_clip(frames=70, seed=0, gaps=True):
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None]
    seq = 80 * np.sin(t / 15 + rng.uniform(0, 6, N)) * rng.uniform(0.1, 1, N) + rng.normal(0, 1, (frames, N))
    if gaps:
        seq[20:23] = np.nan  # tracker lost the face
        seq[40, 5] = np.nan  # one FAP missing
    return seq


@settings(max_examples=30, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 40), st.just(N)),
              elements=st.floats(-3000, 3000) | st.just(np.nan)),
       st.integers(1, 31), st.booleans())
def test_predictive_decodes_the_quantized_values(seq, q, per_frame):
    result = predictive.code(seq, q, per_frame)
    steps = QUANT_STEPS * q
    expected = np.rint(seq / steps) * steps
    assert np.array_equal(np.isnan(result.decoded), np.isnan(seq))
    np.testing.assert_allclose(result.decoded[np.isfinite(seq)], expected[np.isfinite(seq)])
    assert len(result.packet_bytes) == (len(seq) if per_frame else 1)
    assert result.delay_frames == 0


def test_predictive_bytes_fall_with_coarser_quantization():
    seq = _smooth_clip()
    fine, coarse = predictive.code(seq, 1), predictive.code(seq, 8)
    assert coarse.bytes_per_frame < fine.bytes_per_frame
    # per-frame packets are byte-aligned: at least one byte each, never less than one stream
    assert min(fine.packet_bytes) >= 1
    assert predictive.code(seq, 1, per_frame=False).total_bytes <= fine.total_bytes


def test_predictive_rejects_bad_scale():
    with pytest.raises(ValueError):
        predictive.code(_smooth_clip(), 0)


@pytest.mark.parametrize("q", [1, 3, 10])
def test_dct_error_is_bounded_by_the_quantization(q):
    seq = _smooth_clip(frames=67, gaps=False)  # 67: a short last segment too
    result = dct.code(seq, q)
    assert result.delay_frames == dct.SEGMENT - 1
    assert len(result.packet_bytes) == 5
    steps = QUANT_STEPS * q
    # orthonormal DCT: each coefficient off by <= step/2, so per segment RMS <= step/2
    for start in range(0, 64, dct.SEGMENT):
        err = (result.decoded - seq)[start:start + dct.SEGMENT]
        assert np.all(np.sqrt(np.mean(err ** 2, axis=0)) <= steps / 2 + 1e-9)


def test_dct_keeps_gaps_as_gaps():
    seq = _smooth_clip()
    result = dct.code(seq, 2)
    assert np.array_equal(np.isnan(result.decoded), np.isnan(seq))


def test_pca_with_all_components_is_nearly_lossless():
    seq = _smooth_clip(gaps=False)
    basis = pca.PcaBasis.fit(seq, N)
    result = pca.code(seq, basis, bits=16)
    assert rms_error(seq, result.decoded) < 0.01 * np.nanstd(seq)
    assert result.bytes_per_frame == pca.frame_bytes(N, 16) == 45


def test_pca_fewer_components_cost_less_and_lose_more():
    train, test = _smooth_clip(seed=1, gaps=False), _smooth_clip(seed=1, gaps=True)
    errors, sizes = [], []
    for k in (2, 6, 22):
        r = pca.code(test, pca.PcaBasis.fit(train, k), bits=10)
        errors.append(rms_error(test, r.decoded))
        sizes.append(r.bytes_per_frame)
        assert np.isnan(r.decoded[20:23]).all()  # a frame without a face stays empty
    assert errors[0] > errors[1] > errors[2] and sizes[0] < sizes[1] < sizes[2]


def test_measures_round_trip_through_fap_vectors():
    row = {k: float(i) - 10 for i, k in enumerate(MEASURED_KEYS) if not k.endswith("_")}
    vec = faps_from_measures([row, None])
    assert np.isnan(vec[1]).all() and measures_from_faps(vec[1]) is None
    back = measures_from_faps(vec[0])
    assert back["5"] == row["5"] and back["5_"] == -row["5"]
    assert set(back) == set(MEASURED_KEYS)
