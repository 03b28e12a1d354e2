"""The fuzz cases of `fuzz` sent to a real server: does it stay up, log no crash, and serve on?

Each case goes over its own connection (eight at a time); the client sends the bytes, closes
its side, and reads whatever the server answers until it closes.  Afterwards the server must
still be running, have logged no traceback or crashed handler, and accept a real session.
"""

from __future__ import annotations

import random
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from protocol.decoder import StreamDecoder
from protocol.reply import Accept

from lab.session_client import open_session

from .fuzz import make_case
from .processes import fingerprint, start_server


def _send(port: int, data: bytes) -> str:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
            sock.sendall(data)
            sock.shutdown(socket.SHUT_WR)
            while sock.recv(4096):
                pass
        return "ok"
    except OSError as exc:
        return exc.__class__.__name__


def run_server_fuzz(out: Path, cases: int = 300, seed: int = 7) -> dict:
    rng = random.Random(seed)
    fp = fingerprint()
    streams = []
    while len(streams) < cases:
        data, decoder_type = make_case(rng)
        if decoder_type is StreamDecoder:
            # Half the mutated streams carry this server's fingerprint, so they get past the handshake.
            if data.startswith(b"9BYT") and len(data) >= 40 and rng.random() < 0.5:
                data = data[:8] + fp + data[40:]
            streams.append(data)
    server = start_server(out)
    t0 = time.perf_counter()
    try:
        with ThreadPoolExecutor(8) as pool:
            outcomes = list(pool.map(lambda d: _send(server.port, d), streams))
        alive = server.proc.poll() is None
        probe, reply = open_session(server.port, fp, "after-fuzz") if alive else (None, None)
        if probe is not None:
            probe.close()
        log = server.log.read_text(errors="replace")
        return {"cases": cases, "seconds": round(time.perf_counter() - t0, 1), "server_alive": alive,
                "accepted_after": isinstance(reply, Accept),
                "tracebacks_logged": log.count("Traceback (most recent call last)"),
                "handler_crashes_logged": log.count("crashed"),
                "client_errors": {k: outcomes.count(k) for k in set(outcomes) if k != "ok"}}
    finally:
        server.stop()
