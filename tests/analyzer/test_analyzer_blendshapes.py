"""The landmarker's blendshape scores: their names, the CSV's bs_ columns, and the model's generic reading."""

import csv

import cv2
import numpy as np

from analyzer.daemon import Analyzer, AnalyzerConfig
from analyzer.outputs import BLENDSHAPE_COLUMNS, csv_columns
from analyzer.tracker import BLENDSHAPE_NAMES, FaceTracker
from analyzer_helpers import asset


def test_the_names_are_the_landmarkers_own_in_its_order():
    with FaceTracker(video=False, blendshapes=True, transform=False) as tracker:
        result = tracker.landmarker.detect(tracker.prepare(cv2.imread(str(asset("single_face.jpg")))).image)
    assert tuple(c.category_name for c in result.face_blendshapes[0]) == BLENDSHAPE_NAMES


def test_the_csv_carries_the_scores_when_asked(tmp_path):
    table = tmp_path / "s.csv"
    Analyzer(AnalyzerConfig(source=str(asset("single_face.mp4")), csv=str(table), max_frames=5, quiet=True,
                            use_model=False, blendshapes=True)).run()
    rows = list(csv.DictReader(open(table)))
    assert tuple(rows[0]) == csv_columns(blendshapes=True) and len(BLENDSHAPE_COLUMNS) == 52
    faced = [r for r in rows if r["success"] == "1"]
    assert faced
    scores = np.array([[float(r[c]) for c in BLENDSHAPE_COLUMNS] for r in faced])
    assert ((scores >= 0) & (scores <= 1)).all() and scores.max() > 0.05


def test_without_the_flag_the_csv_is_as_before(tmp_path):
    table = tmp_path / "s.csv"
    Analyzer(AnalyzerConfig(source=str(asset("single_face.mp4")), csv=str(table), max_frames=2, quiet=True,
                            use_model=False)).run()
    assert tuple(next(csv.DictReader(open(table)))) == csv_columns()


def test_a_video_measured_against_the_generic_face_is_read_with_its_blendshapes(model):
    from analyzer.pipeline import FrameMeasurer, analyze_frames
    from protocol.model import ExpressionFilter

    measurer = FrameMeasurer(ExpressionFilter(model))
    results = list(analyze_frames(str(asset("single_face.mp4")), neutral="generic", max_frames=6, measurer=measurer))
    assert measurer.neutral_report()["model_evidence_frames"]["generic"] == sum(r.success for r in results) > 0
    replay = ExpressionFilter(model)
    for r in results:
        shapes = model.own_estimate.scores(r.detection.named_blendshapes()) if r.success else None
        expected = replay.update(r.faps, r.timestamp_s, "generic", shapes)
        np.testing.assert_allclose(r.probabilities, expected, atol=1e-12)
    # the default (the session's running neutral) reads the own nodes alone: nothing asks for blendshapes
    plain = list(analyze_frames(str(asset("single_face.mp4")), max_frames=3, measurer=FrameMeasurer(ExpressionFilter(model))))
    assert all(r.detection is None or r.detection.blendshapes is None for r in plain)
