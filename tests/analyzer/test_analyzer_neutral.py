"""Neutral pairing for photo collections: labels TSV (per performer) and explicit map TSV."""

import shutil

import cv2
import numpy as np
import pytest

from analyzer.errors import NeutralError
from analyzer.neutral import LabelledNeutrals, NeutralMap
from analyzer.pipeline import analyze_stills
from analyzer_helpers import asset


@pytest.fixture
def collection(tmp_path):
    """Performer 01: a neutral photo and an identical copy; performer 02: a mirrored face, no neutral."""
    photos = tmp_path / "images"
    photos.mkdir()
    face = cv2.imread(str(asset("single_face.jpg")))
    shutil.copy(asset("single_face.jpg"), photos / "01_neutral.jpg")
    shutil.copy(asset("single_face.jpg"), photos / "01_other.jpg")  # same bytes (re-encoding moves landmarks)
    cv2.imwrite(str(photos / "02_posed.jpg"), cv2.flip(face, 1))
    (tmp_path / "labels.tsv").write_text(
        "path\tperformer\tposed_label\n"
        "images/01_neutral.jpg\t01\tneutral\n"
        "images/01_other.jpg\t01\thappiness\n"
        "images/02_posed.jpg\t02\tsadness\n")
    (tmp_path / "map.tsv").write_text("source\tneutral\nimages/02_posed.jpg\timages/02_posed.jpg\n")
    return tmp_path


def _spread(result):
    return max(abs(v) for v in result.faps.values() if v is not None)


def test_labels_pair_each_photo_with_its_performers_neutral(collection):
    results = {r.name: r for r in analyze_stills(str(collection / "images"),
                                                  neutral_from_labels=collection / "labels.tsv")}
    assert set(results) == {"01_neutral.jpg", "01_other.jpg", "02_posed.jpg"}
    # Same picture as the performer's neutral: every measure is (close to) zero.
    assert _spread(results["01_neutral.jpg"]) < 1e-6
    assert _spread(results["01_other.jpg"]) < 1e-6
    # No neutral for performer 02: the generic face is used, so measures are not zero.
    assert _spread(results["02_posed.jpg"]) > 1.0


def test_map_pairs_explicitly(collection):
    results = {r.name: r for r in analyze_stills(str(collection / "images"), neutral_map=collection / "map.tsv")}
    assert _spread(results["02_posed.jpg"]) < 1e-6
    assert _spread(results["01_other.jpg"]) > 1.0  # not in the map: generic


def test_labels_without_neutral_rows_is_a_clear_error(tmp_path):
    (tmp_path / "l.tsv").write_text("path\tperformer\tposed_label\na.jpg\t1\thappiness\n")
    with pytest.raises(NeutralError, match="no row has posed_label"):
        LabelledNeutrals(tmp_path / "l.tsv")
    (tmp_path / "m.tsv").write_text("image\tneutral\n")
    with pytest.raises(NeutralError, match="missing column"):
        NeutralMap(tmp_path / "m.tsv")


def test_a_photo_measured_against_the_generic_face_is_read_by_the_models_generic_fap_nodes(collection):
    """Performer 02 has no calm photo: its FAPs are measured against the generic face and the
    model reads them with its generic FAP nodes and, with the landmarker's blendshapes, with its
    own nodes on the FAPs estimated against the person's calm face; performer 01's with the own ones."""
    from analyzer.pipeline import FrameMeasurer
    from protocol.model import ExpressionFilter, load_default_model

    model = load_default_model()
    measurer = FrameMeasurer(ExpressionFilter(model))
    results = {r.name: r for r in analyze_stills(str(collection / "images"), measurer=measurer,
                                                  neutral_from_labels=collection / "labels.tsv")}
    assert measurer.neutral_report()["model_evidence_frames"] == {"own": 2, "generic": 1}
    posed = results["02_posed.jpg"]
    shapes = model.own_estimate.scores(posed.detection.named_blendshapes())
    both = ExpressionFilter(model).classify(posed.faps, "generic", shapes, posed.extras)
    generic = ExpressionFilter(model).classify(posed.faps, "generic", extras=posed.extras)
    own = ExpressionFilter(model).classify(posed.faps, "own", extras=posed.extras)
    np.testing.assert_allclose(posed.probabilities, both, atol=1e-12)
    assert not np.allclose(both, generic, atol=1e-6) and not np.allclose(generic, own, atol=1e-6)
    # the extra measures (the inner lip and more) are measured, and only the own stills' reading reads them
    assert posed.extras is not None and all(v is not None for v in posed.extras.values())
    np.testing.assert_array_equal(both, ExpressionFilter(model).classify(posed.faps, "generic", shapes))
    other = results["01_other.jpg"]
    np.testing.assert_allclose(other.probabilities, ExpressionFilter(model).classify(other.faps, "own", extras=other.extras),
                               atol=1e-12)
    assert not np.allclose(other.probabilities, ExpressionFilter(model).classify(other.faps, "own"), atol=1e-6)


def test_a_still_is_classified_with_the_still_weight_not_as_a_video_frame(collection):
    """Each image is one still (`ExpressionFilter.classify`, the model's still weight, as the
    model is evaluated), not one of 30 video frames a second (the filter's frame weight)."""
    from protocol.model import ExpressionFilter, load_default_model

    model = load_default_model()
    results = {r.name: r for r in analyze_stills(str(collection / "images"), expression_filter=ExpressionFilter(model),
                                                  neutral_from_labels=collection / "labels.tsv")}
    for name, r in results.items():
        evidence = "own" if name.startswith("01") else "generic"
        shapes = model.own_estimate.scores(r.detection.named_blendshapes()) if evidence == "generic" else None
        np.testing.assert_allclose(r.probabilities, ExpressionFilter(model).classify(r.faps, evidence, shapes, r.extras),
                                   atol=1e-12)
    posed = results["02_posed.jpg"]  # the 01 photos are the neutral's own bytes: uniform either way
    shapes = model.own_estimate.scores(posed.detection.named_blendshapes())
    as_frame = ExpressionFilter(model).update(posed.faps, None, "generic", shapes)
    assert not np.allclose(posed.probabilities, as_frame, atol=1e-6)
