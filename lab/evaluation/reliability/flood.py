"""A burst of hostile connections while one honest, paced session renders.

The flood is ``connections`` connections opened as fast as the client can (about a second
for 1,000 on loopback), of six kinds in turn: connect and close; 4 KiB of garbage; an HTTP
request; 20 bytes of a header and then silence (held until the server drops it); a whole
header with the wrong model fingerprint; a whole valid header, three frames, close.  The
paced session (30 fps) runs through it; its frames' write times (one PNG each) give the
largest gap between rendered frames.  Memory (PSS) and file descriptors are those of the
server's whole process group.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from protocol.header import Accept, SessionHeader

from .processes import Server, fingerprint, frame_bytes, frame_times, largest_gap_ms, open_session, stream_paced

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


def _settle(server: Server, target: int, timeout: float) -> float:
    """Wait until the group's descriptors are back to ``target`` (or the timeout); seconds waited."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and server.open_fds() > target:
        time.sleep(0.2)
    return time.monotonic() - t0


def run_flood(out: Path, connections: int = 1000, warmup_s: float = 3.0, after_s: float = 8.0) -> dict:
    fp = fingerprint()
    server = Server.start(out)
    try:
        time.sleep(1.0)  # let the server's start-up finish (worker pools, fork server)
        idle = {"mib": server.memory_mib(), "fds": server.open_fds()}
        sock, reply = open_session(server.port, fp, "paced")
        if not isinstance(reply, Accept):
            return {"error": f"the paced session was not accepted: {reply}"}
        total_s = warmup_s + 2.0 + after_s
        paced = threading.Thread(target=stream_paced, args=(sock, int(total_s * 30)), daemon=True)
        t_start = time.time()
        paced.start()
        time.sleep(warmup_s)
        before = {"mib": server.memory_mib(), "fds": server.open_fds()}
        held: list[socket.socket] = []
        lock = threading.Lock()
        t_flood = time.time()
        with ThreadPoolExecutor(32) as pool:
            outcomes = list(pool.map(lambda i: _hostile(KINDS[i % len(KINDS)], server.port, fp, held, lock),
                                     range(connections)))
        flood_s = time.time() - t_flood
        peak = {"mib": server.memory_mib(), "fds": server.open_fds()}
        settle_s = _settle(server, before["fds"], after_s - 1.0)  # the paced session still runs
        after = {"mib": server.memory_mib(), "fds": server.open_fds()}
        paced.join(total_s + 30)
        sock.close()
        for s in held:
            s.close()
        _settle(server, idle["fds"], 15)
        idle_after = {"mib": server.memory_mib(), "fds": server.open_fds()}
        alive = server.proc.poll() is None
        t_probe = time.monotonic()
        probe, probe_reply = open_session(server.port, fp, "after-flood")
        accepted_after = isinstance(probe_reply, Accept)
        probe.close()
        times = frame_times(server.frames, "paced")
        in_flood = [t for t in times if t_flood - 0.5 <= t <= t_flood + flood_s + 5.0]
        return {
            "connections": connections, "kinds": list(KINDS), "flood_seconds": round(flood_s, 2),
            "client_failures": sum(1 for o in outcomes if o not in ("done", "held")),
            "idle": idle, "before": before, "peak": peak, "after": after, "idle_after": idle_after, "settle_seconds": round(settle_s, 1),
            "server_alive": alive, "accepted_after": accepted_after,
            "accept_after_seconds": round(time.monotonic() - t_probe, 2),
            "paced_frames_rendered": len(times), "paced_frames_sent": int(total_s * 30),
            "largest_gap_ms": largest_gap_ms(times), "largest_gap_during_flood_ms": largest_gap_ms(in_flood),
            "paced_seconds": round(time.time() - t_start, 1),
        }
    finally:
        server.stop()
