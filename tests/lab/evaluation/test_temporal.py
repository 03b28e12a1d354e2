"""The time-course numbers of lab.evaluation.temporal on probability tracks whose answer is known."""

import numpy as np
import pytest

from lab.evaluation.temporal import CALM_MAX, HEADER, dynamics_row, pooled_row, shown

U = np.full(6, 1 / 6)


def onehot(i, a):
    return a * np.eye(6)[i] + (1 - a) * U


def test_switches_jumps_saturation_and_the_calm_start():
    fps = 10.0
    track = np.array([U] * 5 + [onehot(0, 0.2)] * 5 + [onehot(0, 1.0)] * 5 + [onehot(1, 0.5)] * 5)
    times = np.arange(len(track)) / fps
    row = dict(zip(HEADER, dynamics_row("x", track, times)))
    duration = times[-1]
    # arg max: uniform (0) -> 0 -> 0 -> 1: one change; shown: neutral, neutral (0.33 <= 0.35), 0, 1: two
    assert row["switches/s (arg max)"] == pytest.approx(1 / duration)
    assert row["switches/s (shown)"] == pytest.approx(2 / duration)
    assert row["share >= 0.99"] == pytest.approx(5 / 20)
    assert row["first 0.5 s: max P"] == pytest.approx(1 / 6)
    big = np.abs(np.diff(track, axis=0)).max(axis=1)
    assert row["p99 |dp|"] == pytest.approx(np.quantile(big, 0.99))
    assert shown(np.array([onehot(2, 0.2), onehot(2, 0.3)])).tolist() == [-1, 2]
    assert onehot(2, 0.2).max() <= CALM_MAX < onehot(2, 0.3).max()


def test_pooled_row_averages_clips():
    a = ["a", 10, 1.0, 2.0, 0.1, 0.0, 0.2]
    b = ["b", 30, 3.0, 4.0, 0.3, 0.5, 0.4]
    assert pooled_row([a, b]) == ["mean over clips", 40, 2.0, 3.0, pytest.approx(0.2), 0.25, pytest.approx(0.3)]
