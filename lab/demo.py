"""`make demo`: the whole system on one clip, as two real processes over loopback TCP.

Starts a synthesizer server, runs the analyzer on the clip against it (with the residual
layer, 16-byte frames: the avatar's jaw, lids and eyes follow the person; ``--nine-bytes`` for
the paper's 9-byte session alone), and writes to the output folder:

* ``demo.mp4`` — the input video and the synthesized face side by side, frame for
  frame, with the six received probabilities drawn as bars under the avatar;
* ``demo.nb`` (the recording: exactly the bytes sent), ``demo.csv`` (the analyzer's rows);
* ``demo_probabilities.png`` (Figs. 13/15) and ``demo_faps.png`` (Figs. 17/22);
* a printed summary: frames, bytes sent, bytes per frame, fps of each process.

The default clip is the pinned ``single_face.mp4`` (neutral to smile) from `lab.assets`.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from analyzer.sources import read_video_frames
from lab.assets import AssetError, asset_path
from lab.palette import EXPRESSION_COLOURS, bgr
from protocol.environment import env_default
from protocol.recording import read_recording
from protocol.stats_json import write_stats_json
from protocol.vocabulary import EXPRESSIONS
from synthesizer import defaults

log = logging.getLogger("ninebyte.demo")

class DemoError(RuntimeError):
    """Something the user can fix: a missing source, a process that failed."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_listening(port: int, proc: subprocess.Popen, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise DemoError(f"the synthesizer exited early with status {proc.returncode}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise DemoError(f"the synthesizer did not listen on port {port} within {timeout:.0f} s")


def draw_bars(width: int, probabilities, height: int = 110) -> np.ndarray:
    """A panel of six labelled horizontal bars, one per expression (BGR uint8)."""
    panel = np.full((height, width, 3), 255, np.uint8)
    row = height / len(EXPRESSIONS)
    label_w = 90
    for i, (name, p) in enumerate(zip(EXPRESSIONS, probabilities)):
        y0, y1 = int(i * row + 2), int((i + 1) * row - 2)
        cv2.putText(panel, name, (4, y1 - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (40, 40, 40), 1, cv2.LINE_AA)
        x1 = label_w + int((width - label_w - 40) * float(p))
        cv2.rectangle(panel, (label_w, y0), (max(label_w + 1, x1), y1), bgr(name), -1)
        cv2.putText(panel, f"{p:.2f}", (width - 36, y1 - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (40, 40, 40), 1,
                    cv2.LINE_AA)
    return panel


def compose_side_by_side(inputs: list[np.ndarray], avatars: list[np.ndarray], probabilities: np.ndarray,
                         out_path: Path, fps: float) -> int:
    """Write input | avatar-over-bars, frame for frame; returns the frames written."""
    n = min(len(inputs), len(avatars), len(probabilities))
    if n == 0:
        raise DemoError("nothing to compose: no frames came back from the synthesizer")
    h = 480
    writer = None
    try:
        for i in range(n):
            src = inputs[i]
            src = cv2.resize(src, (int(round(src.shape[1] * h / src.shape[0])), h))
            bars = draw_bars(int(round(avatars[i].shape[1] * (h - 110) / avatars[i].shape[0])), probabilities[i])
            av = cv2.resize(avatars[i], (bars.shape[1], h - 110))
            frame = np.hstack([src, np.vstack([av, bars])])
            if writer is None:
                writer = cv2.VideoWriter(str(out_path), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                         (frame.shape[1], frame.shape[0]))
                if not writer.isOpened():
                    raise DemoError(f"cannot write {out_path}")
            writer.write(frame)
    finally:
        if writer is not None:
            writer.release()
    return n


def plot_probabilities(probabilities: np.ndarray, fps: float, out_path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(probabilities)) / fps
    fig, ax = plt.subplots(figsize=(9, 3.6), dpi=110)
    for j, name in enumerate(EXPRESSIONS):
        ax.plot(t, probabilities[:, j], label=name, color=EXPRESSION_COLOURS[name], lw=1.8)
    ax.axhline(1 / 6, color="0.6", ls=":", lw=1, label="neutral (1/6)")
    ax.set(xlabel="time (s)", ylabel="P(expression | FAPs so far)", ylim=(0, 1.02), title=title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_path)
    plt.close(fig)


def plot_faps(fap_csv: Path, fps: float, out_path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(fap_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise DemoError(f"{fap_csv} has no rows")
    cols = [c for c in rows[0] if c.startswith("fap_")]
    values = np.array([[float(r[c] or 0.0) for c in cols] for r in rows])
    t = np.arange(len(rows)) / fps
    # Only the FAPs that move: the plot is for reading, like the paper's Figs. 17/22.
    active = [j for j in range(len(cols)) if np.abs(values[:, j]).max() > 1e-6]
    fig, ax = plt.subplots(figsize=(10, 4), dpi=110)
    cmap = plt.get_cmap("tab20")
    for k, j in enumerate(active):
        ax.plot(t, values[:, j], label=cols[j].replace("fap_", "FAP "), color=cmap(k % 20), lw=1.4)
    ax.set(xlabel="time (s)", ylabel="reconstructed FAP value (FAPU)", title=title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_path)
    plt.close(fig)


def _stats(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def run_demo(source: str | None, out_dir: Path, max_frames: int | None = None, size: str = defaults.SIZE,
             residual: bool = True) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    if source is None:
        source = str(asset_path("single_face.mp4"))
    camera = source.startswith("/dev/video")
    if not camera and not Path(source).exists():
        raise DemoError(f"source {source!r} does not exist")
    sessions = out_dir / "sessions"
    shutil.rmtree(sessions, ignore_errors=True)  # the demo's own output folder: last run's sessions go
    limit = max_frames or (300 if camera else None)  # a camera never ends by itself
    _run_both(source, out_dir, sessions, size, limit, residual)
    recording = read_recording(out_dir / "demo.nb")
    fps = recording.header.fps or 30.0
    n = _pictures(source, camera, out_dir, sessions, recording, fps)
    summary = _summary(out_dir, recording, fps, n)
    write_stats_json(out_dir / "demo_summary.json", summary)
    return summary


def _run_both(source: str, out_dir: Path, sessions: Path, size: str, limit: int | None, residual: bool) -> None:
    """The synthesizer as a server, the analyzer streaming the source to it; both stopped cleanly."""
    port = _free_port()
    py = sys.executable
    synth = subprocess.Popen(
        [py, "-m", "synthesizer", "serve", "--listen", f"127.0.0.1:{port}", "--out", str(sessions),
         "--size", size, "--stats-json", str(out_dir / "synthesizer_stats.json")])
    try:
        _wait_listening(port, synth)
        cmd = [py, "-m", "analyzer", source, "--connect", f"127.0.0.1:{port}",
               "--record", str(out_dir / "demo.nb"), "--csv", str(out_dir / "demo.csv"),
               "--stats-json", str(out_dir / "analyzer_stats.json"), "--session-name", "demo",
               "--residual" if residual else "--no-residual"]
        if limit:
            cmd += ["--max-frames", str(limit)]
        rc = subprocess.run(cmd).returncode
        if rc != 0:
            raise DemoError(f"the analyzer failed (exit status {rc})")
    finally:
        # The server renders what it has received, then closes each session's files.
        synth.send_signal(signal.SIGINT)
        try:
            synth.wait(timeout=120)
        except subprocess.TimeoutExpired:
            synth.kill()
            raise DemoError("the synthesizer did not shut down within 120 s")


def _pictures(source: str, camera: bool, out_dir: Path, sessions: Path, recording, fps: float) -> int:
    """demo.mp4 (input | avatar over the bars) and the two plots; returns the frames composed."""
    probabilities = np.array([f.probabilities for f in recording.frames])
    mp4s = sorted(sessions.glob("*.mp4"))
    if not mp4s:
        raise DemoError(f"the synthesizer wrote no session video into {sessions}")
    session_mp4 = mp4s[-1]
    fap_csv = session_mp4.with_suffix("").with_suffix(".faps.csv")
    avatars = read_video_frames(session_mp4)
    inputs = [] if camera else read_video_frames(source)
    if not inputs:  # a camera cannot be read twice: show the avatar alone
        inputs = [np.zeros_like(a) for a in avatars]
    n = compose_side_by_side(inputs, avatars, probabilities, out_dir / "demo.mp4", fps)
    plot_probabilities(probabilities, fps, out_dir / "demo_probabilities.png",
                       f"Expression probabilities received ({Path(source).name})")
    if fap_csv.exists():
        plot_faps(fap_csv, fps, out_dir / "demo_faps.png", "FAPs reconstructed at the synthesizer")
    return n


def _summary(out_dir: Path, recording, fps: float, composed: int) -> dict:
    size_bytes = (out_dir / "demo.nb").stat().st_size
    header_bytes = len(recording.raw_header)
    a, s = _stats(out_dir / "analyzer_stats.json"), _stats(out_dir / "synthesizer_stats.json")
    return {
        "frames": len(recording.frames),
        "frames_composed": composed,
        "bytes_sent": size_bytes,
        "header_bytes": header_bytes,
        "bytes_per_frame": (size_bytes - header_bytes) / max(1, len(recording.frames)),
        "analyzer_fps": a.get("fps"),
        "synthesizer_fps": s.get("fps"),
        "kbit_per_s": recording.header.frame_bytes * 8 * fps / 1000,
        "layout": "9 bytes + residual layer" if recording.header.residual else "9 bytes",
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.demo", description=__doc__.splitlines()[0])
    parser.add_argument("--source", default=env_default("NINEBYTE_DEMO_SOURCE"),
                        help="video file or /dev/videoN (default: the pinned sample clip)")
    parser.add_argument("--out", default="out", type=Path, help="output folder (default: out)")
    parser.add_argument("--max-frames", type=int, default=None)
    parser.add_argument("--size", default=defaults.SIZE, help=f"avatar render size WxH (default {defaults.SIZE})")
    parser.add_argument("--nine-bytes", action="store_true",
                        help="the paper's 9-byte frames alone (default: with the residual layer, 16 bytes a frame)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.source and args.source.startswith("/dev/video") and not Path(args.source).exists():
        print(f"demo: no camera at {args.source} (is a webcam plugged in and passed through?)", file=sys.stderr)
        return 2
    try:
        s = run_demo(args.source, args.out, args.max_frames, args.size, residual=not args.nine_bytes)
    except (DemoError, AssetError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    print(f"demo: {s['frames']} frames ({s['layout']}), {s['bytes_sent']} bytes sent ({s['header_bytes']}-byte header + "
          f"{s['bytes_per_frame']:.0f} bytes per frame = {s['kbit_per_s']:.2f} kbit/s), "
          f"analyzer {s['analyzer_fps'] or 0:.1f} fps, synthesizer {s['synthesizer_fps'] or 0:.1f} fps")
    print(f"demo: wrote {args.out}/demo.mp4, demo.nb, demo.csv, demo_probabilities.png, demo_faps.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
