"""The report's layered-stream helper: the issue's FAP-fidelity figure for any coder."""

from __future__ import annotations

import numpy as np

from lab.evaluation.fap_sequence import CODED_FAPS
from lab.evaluation.residual_report import coded_median_r


def test_coded_median_r_is_one_for_a_perfect_coder_and_zero_for_a_frozen_one():
    rng = np.random.default_rng(0)
    t = np.arange(200)
    measured = {"c": np.column_stack([200 * np.sin(t / (5 + j)) + rng.normal(0, 2, len(t))
                                      for j in range(len(CODED_FAPS))])}
    assert coded_median_r(measured, measured) == 1.0
    assert coded_median_r(measured, {"c": np.zeros_like(measured["c"])}) == 0.0
