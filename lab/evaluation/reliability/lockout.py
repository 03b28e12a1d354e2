"""Slow clients holding a server at its limit: how long until a real session gets in.

Two kinds of dripping client, ``count`` of a kind per run (the server's default limit is 16
sessions):
* handshake drippers send a session header one byte a second;
* frame drippers send a valid header, then one frame every three seconds.
Either kind may reconnect as soon as the server drops it, as a persistent attacker would (on
loopback every client has the same address, the real one too, so no per-address limit helps).
A real client then asks for a session every 0.25 s (BUSY and drops are retried) until it is
accepted or ``give_up_s`` pass.
"""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

from protocol.header import SessionHeader
from protocol.reply import Accept

from lab.session_client import open_session

from .processes import fingerprint, frame_bytes, start_server


def _drip(kind: str, port: int, fp: bytes, stop: threading.Event, name: str, reconnect: bool) -> None:
    header = SessionHeader(30, fp, session_name=name).encode()
    first = True
    while not stop.is_set() and (first or reconnect):
        first = False
        try:
            sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        except OSError:
            stop.wait(0.2)
            continue
        try:
            if kind == "handshake":
                for byte in header:
                    if stop.wait(1.0):
                        break
                    sock.sendall(bytes([byte]))
            else:
                sock.sendall(header)
                i = 0
                while not stop.wait(3.0):
                    sock.sendall(frame_bytes(i))
                    i += 1
        except OSError:
            pass  # dropped by the server: come straight back
        finally:
            sock.close()


def time_to_accept(port: int, fp: bytes, give_up_s: float) -> tuple[float | None, int]:
    """Seconds until a session is accepted (None: not within ``give_up_s``), and the attempts made."""
    t0 = time.monotonic()
    attempts = 0
    while time.monotonic() - t0 < give_up_s:
        attempts += 1
        try:
            sock, reply = open_session(port, fp, "real-user", timeout=5)
            sock.close()
            if isinstance(reply, Accept):
                return time.monotonic() - t0, attempts
        except OSError:
            pass
        time.sleep(0.25)
    return None, attempts


def run_lockout(out: Path, kind: str, reconnect: bool, count: int = 16, give_up_s: float = 30.0) -> dict:
    fp = fingerprint()
    server = start_server(out / f"{kind}-{'reconnecting' if reconnect else 'once'}")
    stop = threading.Event()
    drippers = [threading.Thread(target=_drip, args=(kind, server.port, fp, stop, f"drip{i}", reconnect),
                                 daemon=True) for i in range(count)]
    try:
        time.sleep(1.0)
        for t in drippers:
            t.start()
        time.sleep(2.0)  # every dripper connected and started dripping
        seconds, attempts = time_to_accept(server.port, fp, give_up_s)
        return {"kind": kind, "reconnect": reconnect, "drippers": count,
                "accepted_after_s": None if seconds is None else round(seconds, 2),
                "give_up_s": give_up_s, "attempts": attempts, "server_alive": server.proc.poll() is None}
    finally:
        stop.set()
        for t in drippers:
            t.join(10)
        server.stop()
