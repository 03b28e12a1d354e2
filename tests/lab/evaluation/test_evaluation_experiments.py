"""The experiment plumbing: ideal curves, corruptions, CSV reading, the report, and one real run."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lab.evaluation.clips import DEMO_CLIP, PROJECT_ROOT, read_analyzer_csv
from lab.evaluation.context import Context, Unavailable
from lab.evaluation.course import ideal_course
from lab.evaluation.experiments import run_all
from lab.evaluation.fap_sequence import CODED_FAPS
from lab.evaluation.report import Section, write_report
from lab.evaluation.system import fidelity
from lab.evaluation.tolerance import corrupt
from protocol.facs import MEASURED_KEYS, MEASURES
from protocol.vocabulary import EXPRESSIONS


def test_ideal_course_goes_neutral_apex_neutral_for_each_expression():
    p, spans = ideal_course(frames_per_expression=21, gap=5)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert [e for e, _, _ in spans] == list(EXPRESSIONS)
    np.testing.assert_allclose(p[0], 1 / 6)
    for i, (_, a, b) in enumerate(spans):
        apex = (a + b) // 2
        assert p[apex, i] > 0.99 and p[a, i] < 0.2
        assert np.all(np.diff(p[a:apex + 1, i]) >= -1e-12)  # rises to the apex, then falls
        assert np.all(np.diff(p[apex:b, i]) <= 1e-12)


def test_corruption_is_the_papers_on_fap_4():
    seq = np.arange(30 * len(CODED_FAPS), dtype=float).reshape(30, -1) + 1
    bad, touched = corrupt(seq)
    j = CODED_FAPS.index(4)
    assert bad[13, j] == 0 and bad[15, j] == pytest.approx(1.5 * seq[15, j])
    assert 13 in touched and 15 in touched
    untouched = np.ones_like(seq, bool)
    untouched[touched] = False
    assert np.array_equal(bad[untouched], seq[untouched])
    short, touched_short = corrupt(seq[:14])
    assert touched_short == [13]
    shifted, touched_shifted = corrupt(seq, start=5)
    assert shifted[18, j] == 0 and touched_shifted[:2] == [18, 20]


def test_fidelity_numbers():
    a = np.random.default_rng(0).dirichlet(np.ones(6), 50)
    f = fidelity(a, a)
    assert f.correlation == pytest.approx(1.0) and f.mad == 0.0
    g = fidelity(a, np.full_like(a, 1 / 6))
    assert np.isnan(g.correlation) and g.mad > 0


def test_reads_the_analyzer_csv_with_gaps(tmp_path):
    cols = [MEASURES[k].column for k in MEASURED_KEYS]
    header = ["frame", "timestamp_s", "success", "yaw_deg", "pitch_deg", "roll_deg", *cols,
              *[f"p_{e}" for e in EXPRESSIONS]]
    face = ["0", "0.0", "1", "1.5", "-2", "0", *(["2.5"] * (len(cols) - 1) + [""]), *(["0.1"] * 5 + ["0.5"])]
    noface = ["1", "0.04", "0", "", "", "", *([""] * len(cols)), *(["0.1"] * 5 + ["0.5"])]
    path = tmp_path / "clip.csv"
    path.write_text("\n".join(",".join(r) for r in (header, face, noface)) + "\n")
    clip = read_analyzer_csv(path, "x", 25.0)
    assert clip.n_frames == 2 and clip.measures[1] is None
    assert clip.measures[0][MEASURED_KEYS[0]] == 2.5 and clip.measures[0][MEASURED_KEYS[-1]] is None
    assert clip.pose_deg[0, 1] == -2 and np.isnan(clip.pose_deg[1]).all()
    assert clip.probabilities[0, 5] == 0.5


def test_a_failing_experiment_becomes_a_not_available_line(tmp_path, monkeypatch):
    import lab.evaluation.experiments as ex

    def broken(ctx):
        raise ValueError("boom")

    def missing(ctx):
        raise Unavailable("no data here")

    monkeypatch.setattr(ex, "EXPERIMENTS", (("A", broken), ("B", missing)))
    sections = run_all(Context(tmp_path))
    assert [s.lines for s in sections] == [["not available: ValueError: boom"], ["not available: no data here"]]


def test_report_links_figures_relative(tmp_path):
    s = Section("One")
    s.table(["a", "b"], [[1, 0.5], ["x|y", float("nan")]])
    fig = tmp_path / "figures" / "f.png"
    fig.parent.mkdir()
    fig.write_bytes(b"png")
    s.figure("a figure", fig)
    text = write_report(tmp_path / "report.md", "T", ["pre"], [s]).read_text()
    assert "](figures/f.png)" in text and "| 1 | 0.500 |" in text and "x\\|y" in text and "n/a" in text


@pytest.mark.skipif(not DEMO_CLIP.is_file(), reason="demo clip .assets/single_face.mp4 not fetched")
def test_end_to_end_on_the_demo_clip(tmp_path):
    """The real thing: the analyzer on the demo clip, then the missing-feature, fidelity,
    bit-rate and FAP-fidelity sections; every table filled, every linked figure written."""
    try:
        from protocol.model import load_default_model  # noqa: F401
    except ImportError:
        pytest.skip("protocol.model is not there yet")
    out = tmp_path / "exp"
    proc = subprocess.run([sys.executable, "-m", "lab.evaluation", "--out", str(out), "--clips", "demo",
                           "--only", "2.", "3.", "6.", "7."], cwd=PROJECT_ROOT, capture_output=True, text=True,
                          timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = (out / "report.md").read_text()
    # one clip only: PCA has nothing to learn from leave-one-clip-out, and says so; all else ran
    assert all("PCA" in line for line in report.splitlines() if "not available" in line), report
    assert "this system: 9-byte frame" in report and "| 9.000 | 72.000 | 2.160 | 9 (per frame) | 0 |" in report
    for line in report.splitlines():
        if line.startswith("!["):
            assert (out / line.split("](")[1].rstrip(")")).is_file()
    assert list((out / "cache").glob("demo-*.csv")) and list((out / "cache").glob("demo-*.nb"))
    # the FAP-fidelity table: the demo replayed through the synthesizer, its smile FAPs move
    section7 = report.split("## 7.")[1]
    demo_row = next(line for line in section7.splitlines() if line.startswith("| demo |"))
    assert int(demo_row.split("|")[2]) > 0 and "n/a" not in demo_row.split("|")[5]
