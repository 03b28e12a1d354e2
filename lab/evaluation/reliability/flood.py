"""A burst of hostile connections while one honest, paced session renders.

The flood is ``connections`` connections opened as fast as the client can (about a second
for 1,000 on loopback), of six kinds in turn: connect and close; 4 KiB of garbage; an HTTP
request; 20 bytes of a header and then silence (held until the server drops it); a whole
header with the wrong model fingerprint; a whole valid header, three frames, close.  The
paced session (30 fps, streamed by a process of its own: `paced_sender`) runs through it; the
server's ``max_gap_ms`` gives its largest gap between rendered frames, reported beside its
sender's own largest gap between sends.  Memory (PSS) and file descriptors are those of the
server's whole process group.  `run_session_burst` is the gentler case of issue 12's item 6:
fifteen honest sessions starting at once beside the paced one; `run_beside_flat_out` the case
of a recording pushed to the server as fast as its socket takes it, beside a live session on
the same render worker.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from protocol.header import SessionHeader
from protocol.reply import Accept

from lab.serve_process import ServeProcess
from lab.session_client import open_session, send_paced

from .paced_sender import PacedSender
from .processes import fingerprint, frame_bytes, start_server

KINDS = ("close", "garbage", "http", "partial-header", "wrong-model", "valid-then-close")


def _hostile(kind: str, port: int, fp: bytes, held: list, lock: threading.Lock) -> str:
    try:
        sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    except OSError as exc:
        return f"connect failed: {exc.__class__.__name__}"
    try:
        if kind == "garbage":
            sock.sendall(os.urandom(4096))
        elif kind == "http":
            sock.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
        elif kind == "partial-header":
            sock.sendall(SessionHeader(30, fp).encode()[:20])
            with lock:
                held.append(sock)
            return "held"
        elif kind == "wrong-model":
            sock.sendall(SessionHeader(30, bytes(32)).encode())
        elif kind == "valid-then-close":
            sock.sendall(SessionHeader(30, fp, session_name="flood").encode() + b"".join(frame_bytes(i) for i in range(3)))
        sock.close()
        return "done"
    except OSError as exc:
        sock.close()
        return f"send failed: {exc.__class__.__name__}"


def _settle(server: ServeProcess, fds: int, processes: int, timeout: float) -> float:
    """Wait until the group is back to ``fds`` descriptors and ``processes`` processes (the flood's
    sessions ended, their render processes gone), or the timeout; seconds waited."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and (server.open_fds() > fds or len(server.group()) > processes):
        time.sleep(0.2)
    return time.monotonic() - t0


def _wait_frames(server: ServeProcess, count: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and server.rendered("paced") < count:
        time.sleep(0.1)


def _snapshot(server: ServeProcess) -> dict:
    return {"mib": server.memory_mib(), "fds": server.open_fds(), "processes": len(server.group())}


def _one_flood(server: ServeProcess, fp: bytes, connections: int, settle_s: float, target: dict) -> dict:
    """One burst; what it did and the group once it has settled back to ``target``."""
    held: list[socket.socket] = []
    lock = threading.Lock()
    t0 = time.time()
    with ThreadPoolExecutor(32) as pool:
        outcomes = list(pool.map(lambda i: _hostile(KINDS[i % len(KINDS)], server.port, fp, held, lock),
                                 range(connections)))
    seconds = time.time() - t0
    peak = _snapshot(server)
    for s in held:  # the attacker gives up; the server may already have dropped them
        s.close()
    waited = _settle(server, target["fds"], target["processes"], settle_s)
    failures = Counter(o for o in outcomes if o not in ("done", "held"))
    return {"started": t0, "seconds": round(seconds, 2), "peak": peak, "after": _snapshot(server),
            "settle_seconds": round(waited, 1), "client_failures": sum(failures.values()),
            "failure_kinds": dict(failures)}


def run_flood(out: Path, connections: int = 1000, rounds: int = 2, warmup_s: float = 2.0,
              settle_s: float = 20.0, flags: tuple[str, ...] = ()) -> dict:
    """``flags``: more of the server's flags.  ``before`` is measured with the paced session
    running (its render process and the fork server started); then ``rounds`` bursts, each
    measured once its connections and sessions are gone, the paced session still running
    (memory that grows from one burst to the next is a leak; what the first one adds and the
    second does not is the process's high-water mark)."""
    fp = fingerprint()
    server = start_server(out, *flags)
    try:
        time.sleep(1.0)  # let the server's start-up finish
        idle = _snapshot(server)
        sender = PacedSender(server.port, fp)
        reply = sender.start()
        if not isinstance(reply, Accept):
            sender.stop()
            return {"error": f"the paced session was not accepted: {reply}"}
        # "before" once the paced session renders (its render process up, its files open): under
        # load a render process takes seconds to start, and its descriptors are not the flood's.
        _wait_frames(server, int(warmup_s * 30), 120)
        before = _snapshot(server)
        bursts = [_one_flood(server, fp, connections, settle_s, before) for _ in range(rounds)]
        time.sleep(1.0)  # a last second of frames after the flood
        sent, send_gap = sender.stop()
        _wait_frames(server, sent, 30)  # the frames still in flight get rendered
        alive = server.proc.poll() is None
        probe, probe_reply = open_session(server.port, fp, "after-flood")
        probe.close()
        result = {
            "connections": connections, "rounds": rounds, "kinds": list(KINDS), "idle": idle, "before": before,
            "bursts": bursts, "server_alive": alive, "accepted_after": isinstance(probe_reply, Accept),
            "paced_frames_sent": sent, "paced_send_gap_ms": send_gap,
        }
    finally:
        server.stop()
    paced_stats = server.session_stats("paced") or {}
    result["paced_frames_rendered"] = paced_stats.get("frames")
    result["largest_gap_ms"] = paced_stats.get("max_gap_ms")
    return result


class PacedSessionRefused(Exception):
    """The paced session a probe runs beside was not accepted (the message says what the server answered)."""


def _beside_paced(out: Path, count: int, one, *flags: str) -> tuple[ServeProcess, int, float]:
    """A server (with ``flags``) and a paced 30-fps session "paced" rendering; then ``one(server, fp, i)``
    for ``i < count``, all at once.  (The stopped server, how many returned True, the paced sender's
    own largest gap between sends in ms); `PacedSessionRefused` when the paced session is not accepted."""
    fp = fingerprint()
    server = start_server(out, *flags)
    try:
        time.sleep(1.0)
        sender = PacedSender(server.port, fp)
        reply = sender.start()
        if not isinstance(reply, Accept):
            sender.stop()
            raise PacedSessionRefused(f"the paced session was not accepted: {reply}")
        _wait_frames(server, 60, 120)
        with ThreadPoolExecutor(count) as pool:
            accepted = sum(pool.map(lambda i: one(server, fp, i), range(count)))
        time.sleep(1.0)
        _, send_gap = sender.stop()
    finally:
        server.stop()
    return server, accepted, send_gap


def _gap(server: ServeProcess) -> float | None:
    return (server.session_stats("paced") or {}).get("max_gap_ms")


def run_session_burst(out: Path, sessions: int = 15, seconds: float = 3.0, flags: tuple[str, ...] = ()) -> dict:
    """Issue 12's item 6 case: ``sessions`` honest paced sessions start at once while one paced
    session renders; its largest gap between rendered frames during their start."""
    def one(server: ServeProcess, fp: bytes, i: int) -> bool:
        s, r = open_session(server.port, fp, f"burst{i}")
        try:
            return isinstance(r, Accept) and send_paced(s, frame_bytes, int(seconds * 30)) == int(seconds * 30)
        finally:
            s.close()

    try:
        server, accepted, send_gap = _beside_paced(out, sessions, one, *flags)
    except PacedSessionRefused as exc:
        return {"error": str(exc)}
    return {"sessions": sessions, "accepted": accepted, "largest_gap_ms": _gap(server), "seconds": seconds,
            "paced_send_gap_ms": send_gap}


def run_beside_flat_out(out: Path, flat: int = 3, frames: int = 300, flags: tuple[str, ...] = ()) -> dict:
    """One paced session and ``flat`` sessions that send ``frames`` frames each at once (only the
    server's window holds them back), all on one render worker: the paced session's largest gap."""
    def one(server: ServeProcess, fp: bytes, i: int) -> bool:
        s, r = open_session(server.port, fp, f"flat{i}")
        try:
            if not isinstance(r, Accept):
                return False
            s.sendall(b"".join(frame_bytes(k) for k in range(frames)))
            s.shutdown(socket.SHUT_WR)
            s.settimeout(120)
            s.recv(1024)  # the server ends the session once every frame is rendered
            return True
        finally:
            s.close()

    try:
        server, accepted, send_gap = _beside_paced(out, flat, one, "--render-workers", "1", *flags)
    except PacedSessionRefused as exc:
        return {"error": str(exc)}
    rendered = [(server.session_stats(f"flat{i}") or {}).get("frames") for i in range(flat)]
    return {"flat": flat, "frames": frames, "accepted": accepted, "flat_rendered": rendered,
            "largest_gap_ms": _gap(server), "paced_send_gap_ms": send_gap}
