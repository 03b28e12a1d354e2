"""protocol.model.special: the model's two special functions without scipy, against scipy's own."""

import subprocess
import sys

import numpy as np
import scipy.special

from protocol.asset_dir import PROJECT_ROOT
from protocol.model.special import log_softmax, normal_cdf


def test_log_softmax_is_scipys_and_does_not_overflow():
    rng = np.random.default_rng(3)
    z = rng.normal(scale=40, size=(500, 7))
    z[0] = [1000, 999, -1000, 0, 0, 0, 5]  # exp(1000) overflows unless shifted
    for axis in (0, 1):
        got = log_softmax(z, axis=axis)
        np.testing.assert_allclose(got, scipy.special.log_softmax(z, axis=axis), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.exp(got).sum(axis=axis), 1.0)


def test_normal_cdf_is_scipys_ndtr_in_the_middle_and_both_tails():
    z = np.r_[np.linspace(-8, 8, 2001), -37.0, -20.0, 20.0, 37.0]
    want = scipy.special.ndtr(z)
    np.testing.assert_allclose(normal_cdf(z), want, rtol=1e-12, atol=0)  # relative: the far tail keeps its digits
    assert normal_cdf(np.zeros((2, 3, 2))).shape == (2, 3, 2)


def test_loading_the_model_imports_no_scipy():
    code = "import sys; from protocol.model import load_default_model; load_default_model(); print('scipy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=PROJECT_ROOT, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"
