"""Helpers for the loopback tests: the two real processes as children, a byte-counting TCP relay."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from protocol.asset_dir import PROJECT_ROOT as ROOT


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(predicate, timeout: float, what: str, interval: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


@dataclass
class Synthesizer:
    """`python -m synthesizer serve` as a child process."""

    out: Path
    port: int
    size: str = "160x120"
    extra: list[str] = field(default_factory=list)
    proc: subprocess.Popen | None = None

    def start(self) -> "Synthesizer":
        self.proc = start_serve(["--listen", f"127.0.0.1:{self.port}", "--out", str(self.out), "--size", self.size,
                                 *self.extra], lambda: listening(self.port), "the synthesizer to listen")
        return self

    def stop(self, sig=signal.SIGINT, timeout: float = 60) -> str:
        out, self.proc = stop_serve(self.proc, sig, timeout), None
        return out


def start_serve(args: list[str], ready, what: str) -> subprocess.Popen:
    """``python -m synthesizer serve ARGS`` as a child process, returned once ``ready()`` (its output
    in the assertion if it exits first)."""
    proc = subprocess.Popen([sys.executable, "-m", "synthesizer", "serve", *args],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wait_until(lambda: proc.poll() is not None or ready(), 60, what)
    assert proc.poll() is None, proc.stdout.read()
    return proc


def stop_serve(proc: subprocess.Popen | None, sig, timeout: float) -> str:
    """Send ``sig`` to a `start_serve` process and return its output; one that outlives ``timeout``
    is killed and fails the test."""
    if proc is None:
        return ""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise AssertionError(f"synthesizer did not stop on {sig!r}:\n{out}")
    return out


class CountingRelay:
    """A TCP relay between the analyzer and the synthesizer that counts what the analyzer sends."""

    def __init__(self, target_port: int):
        self.target_port = target_port
        self.sent_by_client: list[bytearray] = []  # one buffer per connection
        self._srv = socket.create_server(("127.0.0.1", 0))
        self.port = self._srv.getsockname()[1]
        self._stop = threading.Event()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        self._srv.settimeout(0.2)
        while not self._stop.is_set():
            try:
                client, _ = self._srv.accept()
            except (socket.timeout, OSError):
                continue
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port))
            except OSError:  # no synthesizer right now: refuse this client, keep relaying later ones
                client.close()
                continue
            buf = bytearray()
            self.sent_by_client.append(buf)
            threading.Thread(target=self._pump, args=(client, upstream, buf), daemon=True).start()
            threading.Thread(target=self._pump, args=(upstream, client, None), daemon=True).start()

    @staticmethod
    def _pump(src, dst, record):
        try:
            while data := src.recv(65536):
                if record is not None:
                    record.extend(data)
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def close(self):
        self._stop.set()
        self._srv.close()


# A file's session waits 5 s for its Accept by default, then analyses anyway (frames before the Accept
# are dropped, as from a camera).  On a loaded 2-core machine several analyzers and synthesizers
# starting at once can take longer than that, or than a short clip lasts: the tests that count every
# frame wait for their session first, so they show the wire, not the machine's load.
ACCEPTED_FIRST = ("--wait-connect", "60")


def run_analyzer(*args: str, timeout: float = 240, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "analyzer", *args, "--quiet"], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


def start_analyzer(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "analyzer", *args, "--quiet"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def count_video_frames(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"{path} does not open"
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n
