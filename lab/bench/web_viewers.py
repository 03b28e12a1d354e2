"""``python -m lab.bench.web_viewers``: N browser tabs watching live sessions through ``serve --web``.

A synthesizer (its own MP4 rendering kept small) serves the viewer; a sender streams a
session at the session's rate (30 fps by default) from a loop of varied frames; Debian's
chromium (headless, through Playwright, `lab.browser`) opens N tabs of the page, each watching
it.  Over a measured window every tab reports (``window.ninebyte``) how many frames it received
and drew, how many it skipped, and how long after its sending the newest drawn frame was drawn.
Also the WebSocket bytes per frame (payload, and on the wire with the 2-byte WebSocket frame
header), and a screenshot of each tab.

Without a GPU the browser draws WebGL in software (``--gl``: Mesa's llvmpipe by default, or
chromium's own SwiftShader), and every tab's frames are drawn by the one GPU process on the
machine's cores: what a tab draws per second there is the machine's limit, not the page's.  So
the bench also reports the CPU time chromium's processes spent per drawn frame (the GPU
process, the tabs' renderers, the rest) and what that allows per tab if chromium had every core
to itself.  Prints the load average: other work on the machine shows up in every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

from protocol.frame import encode_frame
from protocol.reply import Accept
from protocol.stats_json import write_stats_json

from lab.browser import CHROMIUM, DEFAULT_GL, GL_ARGS, launch, webgl_renderer
from lab.session_client import open_session, send_paced

WS_HEADER = 2  # bytes a server-to-page WebSocket frame of < 126 bytes adds (RFC 6455: no mask that way)


def clip(n: int = 90) -> list[bytes]:
    """n frames cycling through the six expressions with the head moving."""
    out = []
    for i in range(n):
        p = np.full(6, 0.02)
        p[(i // 15) % 6] += 0.9 * np.sin(np.pi * (i % 15) / 15) + 0.05
        out.append(encode_frame(p, 25 * np.sin(i / 14), 10 * np.sin(i / 9), 8 * np.sin(i / 11)))
    return out


def accepted_session(port: int, fingerprint: bytes, name: str, fps: float) -> socket.socket:
    """A TCP session to the synthesizer on 127.0.0.1:port, accepted (else RuntimeError)."""
    sock, reply = open_session(port, fingerprint, name, fps, timeout=20)
    if not isinstance(reply, Accept):
        sock.close()
        raise RuntimeError(f"the synthesizer refused the session: {reply}")
    return sock


class Sender(threading.Thread):
    """Streams one session at ``fps`` (wall-clock paced), remembering when each frame left."""

    def __init__(self, port: int, fingerprint: bytes, fps: float, name: str):
        super().__init__(daemon=True)
        self.sock = accepted_session(port, fingerprint, name, fps)
        self.fps, self.frames = fps, clip()
        self.sent_at: dict[int, float] = {}
        self.stop = threading.Event()

    def run(self) -> None:
        def note(i: int) -> None:
            self.sent_at[i] = time.time() * 1000  # wall clock: the page stamps its draws with Date.now()

        send_paced(self.sock, self.frames, sys.maxsize, self.fps, stop=self.stop, on_sent=note)
        self.sock.close()


def measure(page_count: int, fps: float, seconds: float, antialias: str, gl: str, out: Path) -> dict:
    from playwright.sync_api import sync_playwright

    from synthesizer.default_model import default_fingerprint
    from synthesizer.server import run_in_thread
    port, stop = run_in_thread(out / "sessions", port=0, width=96, height=72, idle_timeout=30, workers="thread",
                               web=("127.0.0.1", 0))
    url = f"http://127.0.0.1:{stop.server.web_port}/{'' if antialias == 'auto' else '?antialias=' + antialias}"
    sender = None
    try:
        with sync_playwright() as p:
            browser = launch(p, gl)
            pages = [browser.new_page(viewport={"width": 1100, "height": 640}) for _ in range(page_count)]
            for page in pages:
                page.goto(url, timeout=60000)
                page.wait_for_function("() => window.ninebyte && (window.ninebyte.ready || window.ninebyte.error)",
                                       timeout=120000)
            if error := pages[0].evaluate("() => ninebyte.error"):
                raise RuntimeError(f"the page does not draw with --gl {gl}: {error}")
            renderer = webgl_renderer(pages[0])
            sender = Sender(port, default_fingerprint(), fps, "bench")  # once every tab can watch: no stall
            sender.start()
            for page in pages:
                page.wait_for_function("() => window.ninebyte.frames > 0", timeout=60000)
            time.sleep(2.0)  # settle: every tab has drawn, the sender is at its pace
            before, cpu_before, t0 = [snapshot(page) for page in pages], chromium_cpu_seconds(), time.monotonic()
            time.sleep(seconds)  # the measured window
            after, cpu_after = [snapshot(page) for page in pages], chromium_cpu_seconds()
            span = time.monotonic() - t0
            tabs = [tab_figures(b, a, span, sender.sent_at) for b, a in zip(before, after)]
            for i, page in enumerate(pages):
                page.screenshot(path=str(out / f"tab{i}.png"))
            browser.close()
    finally:
        if sender is not None:
            sender.stop.set()
            sender.join()
        stop()
    cpu = {kind: cpu_after.get(kind, 0.0) - cpu_before.get(kind, 0.0) for kind in cpu_after}
    return {"gl": gl, "webgl_renderer": renderer, **summary(tabs, after, fps, page_count),
            **cpu_figures(cpu, sum(t["drawn_fps"] for t in tabs) * span, span, page_count)}


def chromium_cpu_seconds() -> dict[str, float]:
    """CPU seconds (user + system) so far of the chromium processes under this one, by kind:
    "gpu" (every tab's GL, and the compositor), "renderer" (the tabs' pages), "other"."""
    import psutil
    out = {"gpu": 0.0, "renderer": 0.0, "other": 0.0}
    for proc in psutil.Process().children(recursive=True):
        try:
            cmdline = proc.cmdline()
            if not cmdline or Path(cmdline[0]).name != "chromium":
                continue
            times = proc.cpu_times()
        except psutil.Error:  # it ended meanwhile
            continue
        kind = next((arg.split("=", 1)[1] for arg in cmdline if arg.startswith("--type=")), "")
        kind = {"gpu-process": "gpu", "renderer": "renderer"}.get(kind, "other")
        out[kind] += times.user + times.system
    return out


def cpu_figures(cpu: dict[str, float], drawn: float, span: float, tabs: int) -> dict:
    """Chromium's CPU per drawn frame, and the per-tab rate that allows on every core of the machine."""
    per_draw = {kind: 1000 * seconds / max(drawn, 1) for kind, seconds in cpu.items()}
    total = sum(per_draw.values())
    return {"cpu_ms_per_drawn_frame": per_draw, "chromium_cores_used": sum(cpu.values()) / span,
            "cores": os.cpu_count(), "drawn_fps_per_tab_if_chromium_had_every_core":
                os.cpu_count() * 1000 / total / tabs if total else None}


SNAPSHOT = "() => ({frames: ninebyte.frames, drawn: ninebyte.drawn, dropped: ninebyte.dropped, bytes: ninebyte.bytes,"\
           " last: ninebyte.last ? ninebyte.last.index : -1, drawnAt: ninebyte.drawnAt, showMs: ninebyte.showMs})"


def snapshot(page) -> dict:
    return page.evaluate(SNAPSHOT)


def tab_figures(before: dict, after: dict, span: float, sent_at: dict[int, float]) -> dict:
    return {
        "received_fps": (after["frames"] - before["frames"]) / span,
        "drawn_fps": (after["drawn"] - before["drawn"]) / span,
        "skipped": after["dropped"] - before["dropped"],
        "latency_ms": after["drawnAt"] - sent_at.get(after["last"], after["drawnAt"]),
        "rebuild_ms": after["showMs"],  # synthesis, deformation and normals in the page, per drawn frame
    }


def summary(tabs: list[dict], after: list[dict], fps: float, n: int) -> dict:
    payload = np.mean([a["bytes"] / max(a["frames"], 1) for a in after])  # the header amortised in
    return {
        "tabs": n, "session_fps": fps, "per_tab": tabs,
        "received_fps_min": min(t["received_fps"] for t in tabs),
        "drawn_fps_min": min(t["drawn_fps"] for t in tabs),
        "drawn_fps_mean": float(np.mean([t["drawn_fps"] for t in tabs])),
        "latency_ms_max": max(t["latency_ms"] for t in tabs),
        "rebuild_ms_mean": float(np.mean([t["rebuild_ms"] for t in tabs])),
        "ws_payload_bytes_per_frame": float(payload),
        "ws_wire_bytes_per_frame": float(payload + WS_HEADER),
        "load_average": os.getloadavg(),
    }


def exactness(count: int, gl: str, out: Path) -> dict:
    """One tab, ``count`` frames of `clip` one at a time: the largest distance between a drawn vertex
    and the synthesizer's own (FaceAnimator.pose), against the face's height."""
    from playwright.sync_api import sync_playwright

    from protocol.frame import decode_frame
    from synthesizer.gltf_export import parts
    from synthesizer.default_model import default_fingerprint
    from synthesizer.pipeline import FaceAnimator
    from synthesizer.server import run_in_thread
    animator = FaceAnimator()
    height = float(np.ptp(animator.face.vertices[animator.face.face_vertices], axis=0).max())
    port, stop = run_in_thread(out / "sessions", port=0, width=96, height=72, idle_timeout=60, workers="thread",
                               web=("127.0.0.1", 0))
    worst = 0.0
    try:
        with sync_playwright() as p:
            browser = launch(p, gl)
            page = browser.new_page()
            page.goto(f"http://127.0.0.1:{stop.server.web_port}/", timeout=60000)
            page.wait_for_function("() => window.ninebyte && window.ninebyte.ready", timeout=120000)
            sock = accepted_session(port, default_fingerprint(), "exactness", 30.0)
            page.wait_for_function("() => ninebyte.header && ninebyte.header.sessionName === 'exactness'")
            for i, raw in enumerate(clip()[:count]):
                sock.sendall(raw)
                page.wait_for_function(f"() => ninebyte.last && ninebyte.last.index === {i}", timeout=60000)
                drawn = page.evaluate("() => ninebyte.posedVertices()")
                f = decode_frame(raw)
                want = animator.pose(animator.fap_values(f.probabilities), f.yaw, f.pitch, f.roll)[0]
                for part in parts(animator.face, animator.rig):
                    got = np.asarray(drawn[part.name]).reshape(-1, 3)
                    worst = max(worst, float(np.abs(got - want[part.vertices]).max()))
            sock.close()
            browser.close()
    finally:
        stop()
    return {"frames": count, "max_vertex_error_cm": worst, "face_height_cm": height,
            "max_error_of_face_height": worst / height}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.bench.web_viewers", description=__doc__.splitlines()[0])
    parser.add_argument("--tabs", type=int, default=8)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--seconds", type=float, default=10.0, help="the measured window")
    parser.add_argument("--antialias", choices=("auto", "0", "1"), default="auto")
    parser.add_argument("--gl", choices=sorted(GL_ARGS), default=DEFAULT_GL,
                        help=f"what draws WebGL without a GPU (default {DEFAULT_GL}; lab/browser.py)")
    parser.add_argument("--out", type=Path, default=Path("out/web_viewers"))
    parser.add_argument("--stats-json", type=Path, default=None)
    parser.add_argument("--exactness", type=int, default=0, metavar="FRAMES",
                        help="instead: compare the drawn vertices of FRAMES frames with the synthesizer's")
    args = parser.parse_args(argv)
    from synthesizer.web.files import WebAssetsMissing, check_installed
    try:
        check_installed()
        if not Path(CHROMIUM).exists():
            raise WebAssetsMissing(f"{CHROMIUM} is not installed (make setup installs Debian's chromium)")
    except WebAssetsMissing as exc:
        print(f"web viewers bench skipped: {exc}")  # a machine without a browser: nothing to measure
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    if args.exactness:
        print(json.dumps(exactness(args.exactness, args.gl, args.out), indent=1))
        return 0
    try:
        figures = measure(args.tabs, args.fps, args.seconds, args.antialias, args.gl, args.out)
    except RuntimeError as exc:  # the page cannot draw with this GL, or the synthesizer refused the session
        print(f"web viewers bench: {exc}", file=sys.stderr)
        return 1
    print(json.dumps({k: v for k, v in figures.items() if k != "per_tab"}, indent=1))
    for i, t in enumerate(figures["per_tab"]):
        print(f"  tab {i}: received {t['received_fps']:.1f} fps, drawn {t['drawn_fps']:.1f} fps, "
              f"skipped {t['skipped']}, newest drawn {t['latency_ms']:.0f} ms after it was sent")
    if args.stats_json:
        write_stats_json(args.stats_json, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
