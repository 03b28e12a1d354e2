"""The calm face learned as the session goes (analyzer.running_neutral), on FAP streams whose truth is known."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from analyzer.running_neutral import HALF_LIFE_S, MAX_RATE_FAPU_S, PRIOR_S, CalmZeroPoints, reads_calm
from analyzer_helpers import asset
from protocol.asset_dir import PROJECT_ROOT
from protocol.facs import MEASURED_KEYS

FPS = 30.0
rng = np.random.default_rng(5)


def stream(z: CalmZeroPoints, seconds: float, values: dict[str, float], calm: bool, t0: float, noise=2.0) -> float:
    """Feed `seconds` of frames whose FAPs (against the reference) jitter around `values`."""
    n = int(seconds * FPS)
    for i in range(n):
        frame = {k: values.get(k, 0.0) + rng.normal(0, noise) for k in MEASURED_KEYS if not k.endswith("_")}
        z.observe(frame, t0 + i / FPS, calm)
    return t0 + n / FPS


def zero(z: CalmZeroPoints, key: str) -> float:
    return z.offsets()[key]


def test_a_held_smile_does_not_become_the_neutral():
    """d0-like: 1 s calm, then a smile held twice as long, read as happiness by the model."""
    z = CalmZeroPoints()
    t = stream(z, 1.0, {}, True, 0.0)
    stream(z, 2.0, {"59": 400.0, "60": 380.0, "53": 250.0}, False, t)
    assert abs(zero(z, "59")) < 5 and abs(zero(z, "53")) < 5


def test_a_session_that_starts_smiling_finds_the_calm_face():
    """The reference (first faces) is a smile: calm frames read 300 FAPU of lip corners *below* it.
    Once the person has been calm long enough to outweigh the reference, the calm face is zero."""
    z = CalmZeroPoints()
    t = stream(z, 2.0, {}, True, 0.0)  # the smile the reference was taken from
    calm = {"59": -300.0, "60": -320.0, "53": -150.0}
    t = stream(z, 1.5 * PRIOR_S + 5.0, calm, True, t)
    assert zero(z, "59") == pytest.approx(-300, abs=10) and zero(z, "53") == pytest.approx(-150, abs=10)
    corrected = z.correct({"59": -300.0, "59_": 300.0, "53": 100.0, "3": None})
    assert abs(corrected["59"]) < 10 and abs(corrected["59_"]) < 10  # opposite variant follows
    assert corrected["53"] == pytest.approx(250, abs=10) and corrected["3"] is None  # missing stays missing


def test_a_shifted_neutral_is_followed_and_glides():
    """The person re-seats: the calm face moves by 60 FAPU; the estimate follows within a half-life
    and never moves faster than MAX_RATE_FAPU_S."""
    z = CalmZeroPoints()
    t = stream(z, 20.0, {}, True, 0.0)
    shifted = {"31": 60.0, "32": 60.0}
    path = []
    for _ in range(int(HALF_LIFE_S)):
        t = stream(z, 1.0, shifted, True, t)
        path.append(zero(z, "31"))
    assert path[-1] == pytest.approx(60, abs=5)
    assert np.all(np.abs(np.diff(path)) <= MAX_RATE_FAPU_S + 1e-9)


def test_closed_eyes_and_an_open_jaw_are_not_the_rest_state_even_when_they_last():
    """Eyes shut and jaw dropped for more of the session than not (video_dev d3, d18), read as calm
    by the model: the eyelids' and the jaw's zero stay where they rest (open eyes, closed mouth),
    while a two-sided FAP held as long does move (its mode)."""
    z = CalmZeroPoints()
    t = stream(z, 10.0, {}, True, 0.0)
    stream(z, 15.0, {"19": 1000.0, "20": 1000.0, "3": 900.0, "31": 80.0}, True, t)
    assert abs(zero(z, "19")) < 10 and abs(zero(z, "3")) < 10
    assert zero(z, "31") == pytest.approx(80, abs=10)


def test_calm_reading():
    assert reads_calm(None) and reads_calm(np.full(6, 1 / 6))
    assert not reads_calm(np.array([0.5, 0.1, 0.1, 0.1, 0.1, 0.1]))


@pytest.mark.parametrize("neutral, kind", [(None, "session"), ("first-frames", "first-frames")])
def test_the_csv_and_the_stats_say_which_neutral(tmp_path, neutral, kind):
    out, stats = tmp_path / "a.csv", tmp_path / "s.json"
    args = [sys.executable, "-m", "analyzer", str(asset("single_face.mp4")), "--csv", str(out),
            "--stats-json", str(stats), "--max-frames", "20", "--quiet"] + (["--neutral", neutral] if neutral else [])
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(open(out)))
    assert {r["neutral"] for r in rows} == {kind}
    report = json.loads(stats.read_text())["neutral"]
    assert report["kind"] == kind
    assert ("calm_frames" in report) == (kind == "session") and report.get("frames", 20) == 20


def test_the_estimators_objective_is_the_histogram_correlated_with_its_kernel():
    from scipy.ndimage import correlate1d  # the reference the numpy windows replace

    z = CalmZeroPoints()
    rng = np.random.default_rng(5)
    for _ in range(20):
        z._hist = np.abs(rng.normal(size=z._hist.shape)) * (rng.random(z._hist.shape) < 0.05) * 10
        z._hist[:, [0, -1]] = 3.0  # mass at both ends: the zeros beyond them count
        want = correlate1d(z._hist, z._kernel, axis=1, mode="constant")
        np.testing.assert_allclose(z._scores(), want, rtol=0, atol=1e-9)


def test_the_analyzers_measuring_path_imports_no_scipy():
    code = "import sys, analyzer.pipeline, analyzer.daemon; print(sorted(m for m in sys.modules if m.startswith('scipy')))"
    out = subprocess.run([sys.executable, "-c", code], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"  # scipy (0.5 s, ~18 MB at start) is the lab's, not the analyzer's
