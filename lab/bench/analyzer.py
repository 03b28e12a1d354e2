"""Speed of the analyzer end to end: ``python -m lab.bench.analyzer`` (``make bench``).

For each clip: decode -> track -> pose -> FAPs -> DBN -> 9-byte frames sent over TCP to a
local sink that accepts the session (protocol.header.check_header) and drains it.

* as fast as possible (a file): frames per second (start-up excluded) and per-stage medians;
* as a live source (the same file paced at its frame rate, newest-frame-only capture,
  i.e. ``--realtime``): median capture-to-send latency (capture = the frame leaves the
  decoder; send = its bytes are handed to the kernel) and the capture drops.

Clips: the first of ``../shared/data/video_dev`` (d0.mp4 by default, or ``--clip``) when that
folder is there, and always a generated 640x480 clip (.assets/single_face.mp4 padded to
640x480 and looped to ``--frames`` frames) so the figure exists on a fresh clone.
Other processes on the machine change these figures; run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys
import tempfile
import threading
from pathlib import Path

import cv2
import numpy as np

from analyzer.daemon import Analyzer, AnalyzerConfig
from analyzer.pipeline import load_expression_filter
from analyzer.sources import read_video_frames
from lab.shared_data import SHARED_DATA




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
        from protocol.header import check_header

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


def run_one(clip: Path, sink: SinkServer, realtime: bool, max_frames: int | None) -> dict:
    cfg = AnalyzerConfig(source=str(clip), connect=f"127.0.0.1:{sink.port}", quiet=True, realtime=realtime,
                         max_frames=max_frames, wait_connect_s=5.0, queue_size=256)
    return Analyzer(cfg).run()


def describe(label: str, stats: dict) -> str:
    st = stats["stage_ms"]
    stages = " ".join(f"{k}={v:.2f}" if v is not None else f"{k}=-" for k, v in st.items())
    net = stats.get("network", {})
    return (f"{label}: frames={stats['frames']} with_face={stats['frames_with_face']} fps={stats['fps']:.1f} "
            f"| stage medians ms: {stages} | sent={net.get('sent')} net_dropped={net.get('dropped')}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lab.bench.analyzer", description=__doc__.splitlines()[0])
    p.add_argument("--clip", type=Path, help="a clip to measure (default: video_dev/d0.mp4 when present)")
    p.add_argument("--frames", type=int, default=300, help="length of the generated clip")
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("--no-live", action="store_true", help="skip the live-latency run")
    args = p.parse_args(argv)
    logging.basicConfig(level="ERROR")
    os.environ.setdefault("GLOG_minloglevel", "2")
    _, fingerprint = load_expression_filter()
    sink = SinkServer(fingerprint)
    print(f"analyzer bench on {os.cpu_count()} CPU(s); figures move with other load on the machine")
    clips: list[tuple[str, Path]] = []
    if args.clip:
        clips.append((args.clip.name, args.clip))
    elif (SHARED_DATA / "video_dev" / "d0.mp4").is_file():
        clips.append(("video_dev/d0.mp4", SHARED_DATA / "video_dev" / "d0.mp4"))
    else:
        print(f"(no {SHARED_DATA / 'video_dev'}: measuring the generated clip only)")
    with tempfile.TemporaryDirectory() as tmp:
        clips.append((f"generated 640x480 x{args.frames}", generated_clip(Path(tmp) / "bench.mp4", args.frames)))
        try:
            for label, clip in clips:
                cap = cv2.VideoCapture(str(clip))
                w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
                cap.release()
                print(describe(f"{label} {w}x{h} as fast as possible", run_one(clip, sink, False, args.max_frames)))
                if not args.no_live:
                    live = run_one(clip, sink, True, args.max_frames)
                    net = live["network"]
                    print(f"{label} live (paced at its fps, newest-frame capture): capture-to-send latency "
                          f"median {net['latency_ms']:.1f} ms, capture drops {live['dropped_capture']}, "
                          f"fps {live['fps']:.1f}")
        finally:
            sink.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
