"""``python -m lab.bench.measure``: the analyzer's own work per frame, apart from the landmarker.

What the analyzer's main thread does with each landmarked frame (`analyzer.pipeline.FrameMeasurer`:
pose, FAPs against the session's neutral, the DBN update, the 9-byte frame), timed on one thread over
a clip's landmarks found beforehand: the floor of that thread's share of the two cores, which
it takes from the landmarker's own threads inside the analyzer (`lab.bench.analyzer` prints how
much each thread took there).  Per clip (the clips of `lab.bench.analyzer`): the best and the median
of ``--rounds`` passes, in ms a frame, and the per-stage medians of the last pass.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from analyzer.neutral import NeutralCollector
from analyzer.pipeline import FrameMeasurer, against_first_faces, load_expression_filter, video_tracker
from analyzer.running_neutral import CalmZeroPoints
from analyzer.sources import open_source
from lab.bench.analyzer import add_clip_arguments, clips_to_measure, load

STAGES = ("pose", "faps", "dbn", "send")


def landmarked(clip: Path, max_frames: int) -> list[tuple]:
    """(frame, detection, 0.0) for the clip's first frames, as the analyzer's tracking yields them."""
    src = open_source(str(clip))
    tracker = video_tracker()
    try:
        out = []
        for frame in src.frames():
            out.append((frame, tracker.track(frame.image, frame.timestamp_s), 0.0))
            if len(out) >= max_frames:
                break
        return out
    finally:
        tracker.close()
        src.close()


def measure_pass(tracked: list[tuple], expression_filter) -> tuple[float, list]:
    """One session's worth of `FrameMeasurer.measure` over ``tracked`` (the default session neutral):
    seconds, and the results."""
    m = FrameMeasurer(expression_filter)
    m.neutral_kind, m.zero_points = "session", CalmZeroPoints()
    expression_filter.reset()
    t0 = time.perf_counter()
    results = list(against_first_faces(iter(tracked), NeutralCollector(5), m))
    return time.perf_counter() - t0, results


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lab.bench.measure", description=__doc__.splitlines()[0])
    add_clip_arguments(p, max_frames=150)
    p.add_argument("--rounds", type=int, default=15)
    args = p.parse_args(argv)
    logging.basicConfig(level="ERROR")
    os.environ.setdefault("GLOG_minloglevel", "2")
    expression_filter, _ = load_expression_filter()
    with tempfile.TemporaryDirectory() as tmp:
        for label, clip in clips_to_measure(args, Path(tmp)):
            tracked = landmarked(clip, args.max_frames)
            measure_pass(tracked, expression_filter)  # warm: first calls, caches
            passes = [measure_pass(tracked, expression_filter) for _ in range(args.rounds)]
            per_frame = [seconds / len(tracked) * 1000.0 for seconds, _ in passes]
            stages = {s: statistics.median(r.timings[s] for r in passes[-1][1] if s in r.timings) for s in STAGES}
            print(f"{label}, {len(tracked)} frames ({load()}): measure {min(per_frame):.3f} ms a frame at best, "
                  f"median {statistics.median(per_frame):.3f} (stage medians: "
                  + ", ".join(f"{s} {ms:.3f}" for s, ms in stages.items()) + ")")
    return 0


if __name__ == "__main__":
    sys.exit(main())
