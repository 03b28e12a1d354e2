"""Live-server figures for ``python -m lab.bench.synthesizer``: the real ``synthesizer serve``
as a child process, real sockets on 127.0.0.1, clients paced at 30 fps.

* memory: PSS (``/proc/PID/smaps_rollup``) of the server's whole process group with N live
  sessions, and per extra session;
* keep-up: every session's rendered rate and frames (each frame of each session rendered);
* stalls: the largest gap between two rendered frames of a paced session while a burst of
  sessions starts (the server's own per-session ``max_gap_ms``).
"""

from __future__ import annotations

import math
import signal
import threading
import time
from pathlib import Path

from protocol.frame import encode_frame
from protocol.reply import Accept

import numpy as np

from lab.serve_process import ServeProcess
from lab.session_client import open_session, send_paced


class PacedClient(threading.Thread):
    """One session sending ``fps`` frames per second for ``seconds`` (a head turning, expressions moving)."""

    def __init__(self, port: int, fingerprint: bytes, name: str, fps: float, seconds: float, seed: int):
        super().__init__(daemon=True)
        self.port, self.fingerprint, self.name, self.fps, self.seconds = port, fingerprint, name, fps, seconds
        rng = np.random.default_rng(seed)
        self.frames = [encode_frame(p, *pose) for p, pose in
                       zip(rng.dirichlet(np.ones(6) * 0.5, 90), rng.uniform(-25, 25, (90, 3)))]
        self.sent, self.error = 0, None
        self.largest_send_gap = 0.0  # s: its own longest wait between two sends (the floor of any gap it sees)

    def run(self) -> None:
        count, sent_at = math.ceil(self.fps * self.seconds), []
        try:
            sock, reply = open_session(self.port, self.fingerprint, self.name, self.fps, timeout=30)
            with sock:
                if reply != Accept():
                    raise RuntimeError(f"{self.name}: {reply}")
                send_paced(sock, self.frames, count, self.fps, on_sent=lambda _: sent_at.append(time.perf_counter()))
            if len(sent_at) < count:
                raise RuntimeError(f"{self.name}: the server hung up after {len(sent_at)} of {count} frames")
        except Exception as exc:  # reported with the figures
            self.error = repr(exc)
        finally:
            self.sent = len(sent_at)
            self.largest_send_gap = float(max(np.diff(sent_at), default=0.0))


def _start(out: Path, size: str) -> ServeProcess:
    return ServeProcess.start(out, "--max-sessions", "64", size=size)


def _stop(server: ServeProcess) -> dict:
    """Stop it as a user does (Ctrl-C); what it wrote of its sessions."""
    server.stop(signal.SIGINT, timeout=120)
    if (stats := server.stats()) is None:
        raise RuntimeError(f"the synthesizer wrote no stats; see {server.log}")
    return stats


def _sessions(server: ServeProcess, fingerprint: bytes, n: int, prefix: str, seconds: float, seed: int = 0):
    clients = [PacedClient(server.port, fingerprint, f"{prefix}{k}", 30.0, seconds, seed + k) for k in range(n)]
    for c in clients:
        c.start()
    return clients


def bench_memory_and_keep_up(out: Path, fingerprint: bytes, sessions: int, size: str, seconds: float) -> dict:
    """PSS with ``sessions`` live paced sessions, then with one more; each session's rendered rate."""
    server = _start(out, size)
    try:
        idle = server.memory_mib()
        clients = _sessions(server, fingerprint, sessions, "s", seconds)
        time.sleep(min(seconds / 2, 4.0))  # all live and rendering
        live = server.memory_mib()
        extra = _sessions(server, fingerprint, 1, "extra", seconds / 2, seed=100)
        time.sleep(min(seconds / 4, 2.0))
        plus_one = server.memory_mib()
        for c in clients + extra:
            c.join()
    finally:
        stats = _stop(server)
    sent = {c.name: c.sent for c in clients + extra}
    per = [s for s in stats["sessions"]]
    return {"size": size, "sessions": sessions, "pss_idle_mb": idle, "pss_live_mb": live,
            "pss_per_extra_session_mb": plus_one - live,
            "every_frame_rendered": all(s["frames"] == sent.get(s["session"].rsplit("-", 1)[-1], -1) for s in per),
            "rendered_fps_each": sorted(s["fps"] for s in per if "extra" not in s["session"]),
            "errors": [c.error for c in clients + extra if c.error]}


def bench_burst_gap(out: Path, fingerprint: bytes, burst: int, size: str, seconds: float) -> dict:
    """A paced 30-fps session's largest gap between rendered frames while ``burst`` sessions start at once."""
    server = _start(out, size)
    try:
        paced = _sessions(server, fingerprint, 1, "paced", seconds, seed=7)
        time.sleep(seconds / 3)
        crowd = _sessions(server, fingerprint, burst, "burst", seconds / 3, seed=20)
        for c in paced + crowd:
            c.join()
    finally:
        stats = _stop(server)
    mine = [s for s in stats["sessions"] if s["session"].endswith("paced0")]
    starts = [s["start_ms"] for s in stats["sessions"] if "burst" in s["session"] and s["start_ms"] is not None]
    return {"size": size, "burst": burst, "largest_gap_ms": mine[0]["max_gap_ms"] if mine else None,
            "paced_send_gap_ms": round(1000.0 * paced[0].largest_send_gap, 1),
            "start_ms_median": float(np.median(starts)) if starts else None, "start_ms_max": max(starts, default=None),
            "errors": [c.error for c in paced + crowd if c.error]}
