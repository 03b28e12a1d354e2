"""lab.bench.measure times what the analyzer's main thread does per frame, on landmarks found beforehand."""

from analyzer.pipeline import load_expression_filter
from lab.bench.measure import STAGES, landmarked, measure_pass
from protocol.asset_dir import asset_path


def test_a_pass_measures_every_frame_as_the_analyzer_does():
    tracked = landmarked(asset_path("single_face.mp4"), max_frames=12)
    assert len(tracked) == 12 and all(det is not None for _, det, _ in tracked)
    expression_filter, _ = load_expression_filter()
    seconds, results = measure_pass(tracked, expression_filter)
    assert seconds > 0 and [r.index for r in results] == list(range(12))
    assert all(len(r.frame_bytes) == 9 for r in results)  # the 9-byte frames the analyzer sends
    assert all(set(STAGES) <= set(r.timings) for r in results)  # each frame measured against a neutral
    again = measure_pass(tracked, expression_filter)[1]  # a fresh session each pass: the same frames out
    assert [r.frame_bytes for r in again] == [r.frame_bytes for r in results]
