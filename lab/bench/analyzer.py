"""Speed of the analyzer end to end, next to its floor: ``python -m lab.bench.analyzer`` (``make bench``).

The floor is the landmarker alone: MediaPipe's FaceLandmarker as the pipeline runs it (the same
`analyzer.pipeline.video_tracker`: VIDEO mode, same outputs, same threads, its result read into
arrays the same way, `FaceTracker.landmark`), fed the same frames, already decoded and
converted, one after the other.  The analyzer is the whole daemon on the
file: decode -> track -> pose -> FAPs -> DBN -> 9-byte frames sent over TCP to a local sink that
accepts the session (protocol.reply.check_header) and drains it.  Floor and analyzer are
measured in the same run, interleaved (``--rounds`` pairs, the order alternating), and each
round prints both; the summary per clip is the median of the rounds' ratios and the best
analyzer round over the best floor round.

* as fast as possible (a file): frames per second (start-up excluded) and per-stage medians;
* as a live source (the same file paced at its frame rate, newest-frame-only capture, i.e.
  ``--realtime``): median capture-to-send latency (capture = the frame leaves the decoder;
  send = its bytes are handed to the kernel) and the capture drops.

Clips: the bench clip (.assets/single_face.mp4 letterboxed to 640x480 and looped to
``--frames``), the demo clip (.assets/single_face.mp4, 640x360), and from ``../shared/data`` when
it is there the 720p clip video_dev/s18.mp4 and video_dev/d0.mp4 (512x512); or ``--clip``.
Other processes on the machine move these figures (the load average is printed before and
after); quote them from a quiet machine.
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from analyzer.daemon import Analyzer, AnalyzerConfig
from analyzer.pipeline import load_expression_filter, video_tracker
from analyzer.sources import read_video_frames
from lab.bench.thread_cpu import ThreadCpu
from lab.shared_data import SHARED_DATA

# The OS name of MediaPipe's graph threads, their role in `ThreadCpu`'s accounting.
GRAPH_THREADS = "drishti"


class SinkServer:
    """Accepts sessions on 127.0.0.1:0, replies with check_header's verdict, counts frames."""

    def __init__(self, fingerprint: bytes):
        self.fingerprint = fingerprint
        self.frames = 0
        self._sock = socket.create_server(("127.0.0.1", 0))
        self.port = self._sock.getsockname()[1]
        threading.Thread(target=self._loop, daemon=True).start()

    def _loop(self) -> None:
        while True:
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        from protocol.decoder import NEED_DATA, FrameReceived, HeaderReceived, StreamDecoder
        from protocol.reply import check_header

        decoder = StreamDecoder()
        with conn:
            while data := conn.recv(65536):
                decoder.receive_data(data)
                while (event := decoder.next_event()) is not NEED_DATA:
                    if isinstance(event, HeaderReceived):
                        conn.sendall(check_header(event.raw, self.fingerprint).encode())
                    elif isinstance(event, FrameReceived):
                        self.frames += 1

    def close(self) -> None:
        self._sock.close()


def generated_clip(path: Path, frames: int) -> Path:
    """.assets/single_face.mp4 letterboxed to 640x480 and looped (forward, backward) to `frames`."""
    from lab.assets import asset_path

    src = []
    for f in read_video_frames(asset_path("single_face.mp4")):
        h, w = f.shape[:2]
        scale = min(640 / w, 480 / h)
        f = cv2.resize(f, (int(w * scale), int(h * scale)))
        canvas = np.zeros((480, 640, 3), np.uint8)
        y, x = (480 - f.shape[0]) // 2, (640 - f.shape[1]) // 2
        canvas[y:y + f.shape[0], x:x + f.shape[1]] = f
        src.append(canvas)
    loop = src + src[::-1]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (640, 480))
    for i in range(frames):
        writer.write(loop[i % len(loop)])
    writer.release()
    return path


def landmarker_floor(frames: list[np.ndarray], fps: float, blendshapes: bool) -> dict:
    """The landmarker alone on `frames` (BGR): frames per second over the loop, median ms per call,
    CPU ms per frame (every thread: MediaPipe's graph runs on its own), and ms per frame its graph's
    threads waited for a core."""
    with video_tracker(blendshapes) as tracker:
        images = [tracker.prepare(f) for f in frames]  # conversion is not the landmarker's
        calls = []
        with ThreadCpu() as cpu:
            start = time.perf_counter()
            for i, image in enumerate(images):
                t0 = time.perf_counter()
                tracker.landmark(image, i / fps)  # the call the analyzer's thread makes
                calls.append((time.perf_counter() - t0) * 1000.0)
            wall = time.perf_counter() - start
    return {"fps": len(images) / wall, "median_ms": statistics.median(calls),
            "cpu_ms": 1000.0 * sum(cpu.by_role.values()) / len(images),
            "graph_wait_ms": 1000.0 * cpu.waited_by_role.get(GRAPH_THREADS, 0.0) / len(images)}


def analyzer_run(clip: Path, sink: SinkServer, realtime: bool, max_frames: int | None) -> dict:
    cfg = AnalyzerConfig(source=str(clip), connect=f"127.0.0.1:{sink.port}", quiet=True, realtime=realtime,
                         max_frames=max_frames, wait_connect_s=5.0, queue_size=256)
    return Analyzer(cfg).run()


def describe(stats: dict) -> str:
    stages = " ".join(f"{k}={v:.2f}" if v is not None else f"{k}=-" for k, v in stats["stage_ms"].items())
    net = stats.get("network", {})
    return (f"frames={stats['frames']} with_face={stats['frames_with_face']} | stage medians ms: {stages} "
            f"| sent={net.get('sent')} net_dropped={net.get('dropped')}")


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def measure_clip(label: str, clip: Path, sink: SinkServer, rounds: int, max_frames: int | None) -> dict:
    """Interleaved rounds of floor and analyzer on one clip; prints each and a summary.

    Three summaries, since other load comes and goes: the median of the rounds' ratios; the
    best analyzer round over the best floor round (each at its least disturbed); and the
    landmarker's median call over the analyzer's median interval between results (the pace
    without the stalls other processes cause).  On a quiet machine the three agree."""
    frames = read_video_frames(clip)[:max_frames]
    if not frames:
        raise SystemExit(f"{clip}: no video frames OpenCV can read")
    h, w = frames[0].shape[:2]
    cap = cv2.VideoCapture(str(clip))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    cap.release()
    blendshapes = AnalyzerConfig(source="").blendshapes
    print(f"{label} {w}x{h}, {len(frames)} frames ({load()})")
    floors, analyzers = [], []
    for r in range(rounds):
        runs = [lambda: landmarker_floor(frames, fps, blendshapes),
                lambda: analyzer_run(clip, sink, False, max_frames)]
        first, second = runs if r % 2 == 0 else runs[::-1]
        a, b = first(), second()
        floor, stats = (a, b) if r % 2 == 0 else (b, a)
        floors.append(floor)
        analyzers.append(stats)
        print(f"  round {r + 1}: floor {floor['fps']:6.1f} fps, median call {floor['median_ms']:5.2f} ms | "
              f"analyzer {stats['fps']:6.1f} fps, median interval {stats['interval_ms']:5.2f} ms | "
              f"{stats['fps'] / floor['fps']:.3f} x floor, {floor['median_ms'] / stats['interval_ms']:.3f} by medians")
    print(f"  last analyzer run: {describe(stats)}")
    median = statistics.median(s["fps"] / f["fps"] for f, s in zip(floors, analyzers))
    best_floor, best = max(f["fps"] for f in floors), max(s["fps"] for s in analyzers)
    paced = statistics.median(f["median_ms"] for f in floors) / statistics.median(s["interval_ms"] for s in analyzers)
    print(f"  => {label}: analyzer {median:.3f} x the landmarker's floor (median of {rounds} rounds); "
          f"best rounds: analyzer {best:.1f} fps / floor {best_floor:.1f} fps = {best / best_floor:.3f}; "
          f"by median call / median interval: {paced:.3f}")
    cpu_accounting(label, clip, sink, statistics.median(f["cpu_ms"] for f in floors), len(frames),
                   statistics.median(f["graph_wait_ms"] for f in floors))
    return {"median_ratio": median, "best_fps": best, "best_floor_fps": best_floor, "paced_ratio": paced}


def live_latency(label: str, clip: Path, sink: SinkServer, max_frames: int | None) -> None:
    live = analyzer_run(clip, sink, True, max_frames)
    net = live["network"]
    print(f"  {label} live (paced at its fps, newest-frame capture): capture-to-send latency "
          f"median {net['latency_ms']:.1f} ms, capture drops {live['dropped_capture']}, fps {live['fps']:.1f}")


def cpu_accounting(label: str, clip: Path, sink: SinkServer, floor_cpu_ms: float, n: int,
                   floor_wait_ms: float) -> None:
    """Where the analyzer's CPU time goes per frame, by thread, in the steady state (a run of all
    `n` frames less a run of the first 10: start-up cancels), against the floor's; the pace that
    leaves on two otherwise idle cores (the landmarker's thread cannot go faster than its own work,
    the process not faster than its total work over two cores); and how long MediaPipe's graph
    threads waited for a core, inside the analyzer and alone."""
    if n <= 20 or not ThreadCpu().available:
        return
    runs, waits = [], []
    for frames in (10, n):
        with ThreadCpu() as cpu:
            analyzer_run(clip, sink, False, frames)
        runs.append({k: v for k, v in cpu.by_role.items() if not k.startswith("Thread-")})  # the sink's
        waits.append(cpu.waited_by_role.get(GRAPH_THREADS, 0.0))
    roles = sorted(set(runs[0]) | set(runs[1]))
    per = {r: 1000.0 * (runs[1].get(r, 0.0) - runs[0].get(r, 0.0)) / (n - 10) for r in roles}
    graph_wait = 1000.0 * (waits[1] - waits[0]) / (n - 10)
    # the landmarker's side: the thread that calls it, MediaPipe's graph threads, and the
    # one-thread executor through which MediaPipe's Python API makes its other C calls
    landmarker = sum(v for r, v in per.items() if r in ("track", GRAPH_THREADS) or r.startswith("ThreadPoolExecutor"))
    total = sum(per.values())
    pace = max(landmarker, total / 2.0)
    shown = ", ".join(f"{r} {v:.2f}" for r, v in sorted(per.items(), key=lambda kv: -kv[1]) if abs(v) >= 0.05)
    print(f"  {label} CPU ms per frame: floor {floor_cpu_ms:.2f} | analyzer {total:.2f} ({shown}); "
          f"on two idle cores: {pace:.2f} ms a frame = {floor_cpu_ms / pace:.3f} x floor (estimate); "
          f"the landmarker's graph threads waited for a core {graph_wait:.2f} ms a frame (alone {floor_wait_ms:.2f})")


def add_clip_arguments(p: argparse.ArgumentParser, max_frames: int | None) -> None:
    """The options `clips_to_measure` reads (``--clip``, ``--frames``) and ``--max-frames``, for each bench of clips."""
    p.add_argument("--clip", type=Path, action="append", help="a clip to measure (repeatable; default: see above)")
    p.add_argument("--frames", type=int, default=300, help="length of the generated bench clip")
    p.add_argument("--max-frames", type=int, default=max_frames)


def clips_to_measure(args, tmp: Path) -> list[tuple[str, Path]]:
    from lab.assets import asset_path

    if args.clip:
        return [(c.name, c) for c in args.clip]
    clips = [(f"bench clip (generated, x{args.frames})", generated_clip(tmp / "bench.mp4", args.frames)),
             ("demo clip single_face.mp4", asset_path("single_face.mp4"))]
    for name in ("s18.mp4", "d0.mp4"):
        if (SHARED_DATA / "video_dev" / name).is_file():
            clips.append((f"video_dev/{name}", SHARED_DATA / "video_dev" / name))
        else:
            print(f"(no {SHARED_DATA / 'video_dev' / name}: skipped)")
    return clips


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lab.bench.analyzer", description=__doc__.splitlines()[0])
    add_clip_arguments(p, max_frames=None)
    p.add_argument("--rounds", type=int, default=7, help="floor/analyzer pairs per clip")
    p.add_argument("--no-live", action="store_true", help="skip the live-latency runs")
    p.add_argument("--switch-interval", type=float, default=None,
                   help="the interpreter's thread switch interval in seconds (sys.setswitchinterval; "
                        "Python's default 0.005): does the landmarker's thread wait for the GIL?")
    args = p.parse_args(argv)
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)
    logging.basicConfig(level="ERROR")
    os.environ.setdefault("GLOG_minloglevel", "2")
    _, fingerprint = load_expression_filter()
    sink = SinkServer(fingerprint)
    print(f"analyzer bench on {os.cpu_count()} CPU(s); figures move with other load on the machine")
    with tempfile.TemporaryDirectory() as tmp:
        try:
            for label, clip in clips_to_measure(args, Path(tmp)):
                measure_clip(label, clip, sink, args.rounds, args.max_frames)
                if not args.no_live:
                    live_latency(label, clip, sink, args.max_frames)
        finally:
            sink.close()
    print(f"done ({load()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
