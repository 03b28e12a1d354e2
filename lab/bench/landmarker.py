"""What the landmarker's time per frame depends on: ``python -m lab.bench.landmarker``.

MediaPipe's FaceLandmarker alone, on each clip's frames (decoded and converted beforehand),
in each configuration, the configurations interleaved round by round so that other load on
the machine falls on all of them alike.  Per call it records the wall time and the process's
CPU time (all threads: MediaPipe runs its graph on threads of its own); CPU time barely moves
with other processes' load, wall time does.  It answers, per clip:

* detection rerun every frame?  VIDEO mode (tracking from the last landmarks) against IMAGE
  mode (face detection on every call), and how many VIDEO calls cost as much as IMAGE ones;
* blendshapes and the facial transformation matrix: their cost, each on and off;
* the call's thread: made from the caller's thread (as `analyzer.landmarker_output` does) against
  on MediaPipe's one-thread executor (as its wrapper does, and the analyzer did before);
* threads: CPU time over wall time of the loop (1.0: the graph runs one call at a time on
  one core whatever its thread count; this build offers no thread-count option);
* image size and colour conversion: the BGR->RGB conversion and the mediapipe.Image copy
  per frame (`analyzer.tracker.FaceTracker.prepare`), which the pipeline does in its decode
  thread, against the landmarker call itself; and decoding, in that same thread;
* the other core (``--busy-neighbour``): the landmarker alone, then beside a busy loop on the
  other core, then alone again: how much the analyzer's other threads can cost it at best.

Clips as `lab.bench.analyzer` (the bench clip, the demo clip, video_dev's s18 and d0) or ``--clip``.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from analyzer.sources import read_video_frames
from analyzer.tracker import FaceTracker
from lab.bench.analyzer import add_clip_arguments, clips_to_measure, landmarker_floor, load

# (label, FaceTracker options); the first is the pipeline's (`analyzer.pipeline.video_tracker`).
# "on the executor" is the first made through MediaPipe's own dispatch (`through_executor`).
CONFIGS = (
    ("video", dict(video=True, blendshapes=False, transform=False)),
    ("video, on the executor", dict(video=True, blendshapes=False, transform=False)),
    ("video+blendshapes", dict(video=True, blendshapes=True, transform=False)),
    ("video+matrix", dict(video=True, blendshapes=False, transform=True)),
    ("video+both (before)", dict(video=True, blendshapes=True, transform=True)),
    ("image mode", dict(video=False, blendshapes=False, transform=False)),
)


def through_executor(tracker: FaceTracker) -> None:
    """Make the tracker's C call on MediaPipe's one-thread executor, as its wrapper does (the
    dispatcher adds and checks the error argument itself), everything else unchanged."""
    on_executor = tracker.landmarker._lib.MpFaceLandmarkerDetectForVideo
    tracker._reader._detect = lambda *args: on_executor(*args[:-1]) or 0  # status 0: it raised otherwise


def time_calls(images: list, options: dict, fps: float, executor: bool = False) -> dict:
    """Wall and CPU milliseconds of each landmarker call, and CPU/wall over the whole loop."""
    wall, cpu = [], []
    with FaceTracker(**options) as tracker:
        if executor:
            through_executor(tracker)
        w_start, c_start = time.perf_counter(), time.process_time()
        for i, image in enumerate(images):
            w0, c0 = time.perf_counter(), time.process_time()
            tracker.landmark(image, i / fps)
            wall.append((time.perf_counter() - w0) * 1000.0)
            cpu.append((time.process_time() - c0) * 1000.0)
        busy = (time.process_time() - c_start) / (time.perf_counter() - w_start)
    return {"wall": wall, "cpu": cpu, "busy": busy}


def time_prepare(frames: list[np.ndarray]) -> tuple[float, list]:
    """Median CPU ms of `FaceTracker.prepare` per frame, and the prepared images.

    Timed with each image dropped before the next is made, as the analyzer's decode thread holds
    only a few at a time (`analyzer.capture.Prefetcher`) and so reuses their memory.  Timed while
    they are all kept, each lands on fresh pages and costs 4-5x as much (page faults: 1.06 against
    0.23 ms at 640x360, 3.3 against 0.7 ms at 1280x720, measured here), which is the bench's list,
    not the analyzer."""
    with FaceTracker(video=True, blendshapes=False, transform=False) as tracker:
        cpu = []
        for f in frames:
            c0 = time.process_time()
            tracker.prepare(f)
            cpu.append((time.process_time() - c0) * 1000.0)
        images = [tracker.prepare(f) for f in frames]  # the landmarker's inputs, untimed
    return statistics.median(cpu), images


def time_decode(clip: Path, max_frames: int | None) -> float:
    """Median CPU ms (all threads: FFmpeg decodes on threads of its own) to decode one frame."""
    import cv2

    cap = cv2.VideoCapture(str(clip), cv2.CAP_FFMPEG)
    cpu = []
    try:
        while max_frames is None or len(cpu) < max_frames:
            c0 = time.process_time()
            ok, _ = cap.read()
            if not ok:
                break
            cpu.append((time.process_time() - c0) * 1000.0)
    finally:
        cap.release()
    return statistics.median(cpu)


def measure_clip(label: str, clip: Path, rounds: int, max_frames: int | None) -> None:
    import cv2

    frames = read_video_frames(clip)[:max_frames]
    decode_ms = time_decode(clip, max_frames)
    cap = cv2.VideoCapture(str(clip))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    cap.release()
    h, w = frames[0].shape[:2]
    prepare_ms, images = time_prepare(frames)
    print(f"{label} {w}x{h}, {len(frames)} frames ({load()}); CPU per frame: decode {decode_ms:.2f} ms, "
          f"prepare (BGR->RGB, mediapipe.Image) {prepare_ms:.2f} ms")
    runs: dict[str, list[dict]] = {name: [] for name, _ in CONFIGS}
    for r in range(rounds):
        order = CONFIGS if r % 2 == 0 else CONFIGS[::-1]
        for name, options in order:
            runs[name].append(time_calls(images, options, fps, executor=name.endswith("on the executor")))
    image_cpu = statistics.median(c for run in runs["image mode"] for c in run["cpu"][1:])
    for name, _ in CONFIGS:
        wall = [x for run in runs[name] for x in run["wall"][1:]]  # the first call starts the graph
        cpu = [x for run in runs[name] for x in run["cpu"][1:]]
        busy = statistics.median(run["busy"] for run in runs[name])
        line = (f"  {name:20s} wall median {statistics.median(wall):6.2f} ms  CPU median {statistics.median(cpu):6.2f} ms"
                f"  CPU/wall {busy:4.2f}")
        if name == "video":
            rerun = sum(c >= 0.95 * image_cpu for c in cpu)
            line += f"  calls costing as much as image mode: {rerun}/{len(cpu)}"
        print(line)


def busy_neighbour(label: str, clip: Path, max_frames: int | None) -> None:
    """The landmarker (the analyzer's configuration) alone, beside a busy loop, alone again."""
    frames = read_video_frames(clip)[:max_frames]
    for trial in ("alone", "beside a busy loop", "alone"):
        loop = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if trial != "alone" else None
        try:
            time.sleep(0.5 if loop else 0.0)
            r = landmarker_floor(frames, 30.0, False)
        finally:
            if loop:
                loop.kill()
                loop.wait()
        print(f"  {label} {trial}: {r['fps']:.1f} fps, median call {r['median_ms']:.2f} ms, "
              f"{r['cpu_ms']:.2f} CPU-ms a frame ({load()})")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lab.bench.landmarker", description=__doc__.splitlines()[0])
    add_clip_arguments(p, max_frames=150)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--busy-neighbour", action="store_true",
                   help="instead: the landmarker alone and beside a busy loop on the other core")
    args = p.parse_args(argv)
    logging.basicConfig(level="ERROR")
    os.environ.setdefault("GLOG_minloglevel", "2")
    print(f"landmarker bench on {os.cpu_count()} CPU(s), {len(os.listdir('/proc/self/task'))} threads at start")
    with tempfile.TemporaryDirectory() as tmp:
        for label, clip in clips_to_measure(args, Path(tmp)):
            if args.busy_neighbour:
                busy_neighbour(label, clip, args.max_frames)
            else:
                measure_clip(label, clip, args.rounds, args.max_frames)
    print(f"done ({load()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
