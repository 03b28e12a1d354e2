"""Helpers for the analyzer tests: asset paths, polling, a real TCP synthesizer stand-in.

A plain module (not conftest) so test files can import it by name under pytest's default
import mode, which puts this folder on sys.path.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import pytest


def asset(name: str) -> Path:
    from lab.assets import AssetError, asset_path

    try:
        return asset_path(name)
    except AssetError as exc:
        pytest.skip(str(exc))


def write_black_png(path: Path, width: int, height: int, rows_per_block: int = 64) -> Path:
    """A valid all-black RGB PNG of any size, written in a fraction of a second.

    After a full flush deflate starts afresh, so one compressed block of black rows can be
    repeated; the Adler-32 of n zero bytes is (n mod 65521) << 16 | 1.
    """
    row = bytes(1 + 3 * width)  # filter byte 0, then black pixels
    block = row * rows_per_block
    c = zlib.compressobj(9)
    first = c.compress(block) + c.flush(zlib.Z_FULL_FLUSH)
    again = c.compress(block) + c.flush(zlib.Z_FULL_FLUSH)
    assert first[2:] == again  # zlib header, then identical blocks
    full, rest = divmod(height, rows_per_block)
    tail = b""
    if rest:
        t = zlib.compressobj(9)
        tail = (t.compress(row * rest) + t.flush(zlib.Z_FULL_FLUSH))[2:]
    adler = ((len(row) * height) % 65521) << 16 | 1
    data = first[:2] + again * full + tail + b"\x03\x00" + struct.pack(">I", adler)  # empty final block

    def chunk(kind: bytes, payload: bytes) -> bytes:
        return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)  # 8-bit RGB
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", data) + chunk(b"IEND", b""))
    return path


def wait_for(predicate, timeout: float = 10.0, interval: float = 0.01) -> bool:
    """Poll until predicate() is true or the deadline passes (no fixed sleeps)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()


@dataclass
class Session:
    header: object = None
    reply: object = None
    frames: list = field(default_factory=list)
    ended: bool = False


class FrameServer:
    """A tiny synthesizer: checks the header with protocol.reply.check_header, replies, counts frames.

    ``close_after`` closes a session (and stops listening) once it has that many frames,
    to exercise the analyzer's reconnect; ``reject`` (a `protocol.reply.Reject`) answers
    every header with it instead (a full server: BUSY).
    """

    def __init__(self, fingerprint: bytes, port: int = 0, close_after: int | None = None, reject=None, tls=None):
        self.fingerprint = fingerprint
        self.tls = tls  # an ssl.SSLContext (server side): every connection is TLS
        self.close_after = close_after
        self.reject = reject
        self.sessions: list[Session] = []
        self._conns: list[socket.socket] = []
        self._stop = threading.Event()
        self._stop_listening = threading.Event()
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", port))
        self.listener.listen(4)
        self.listener.settimeout(0.1)
        self.port = self.listener.getsockname()[1]
        self.closed_listening = threading.Event()
        self._thread = threading.Thread(target=self._accept_loop, daemon=True)
        self._thread.start()

    def _accept_loop(self) -> None:
        # Only this thread touches the listener, so it is really closed (port free) when
        # closed_listening is set.
        try:
            while not self._stop.is_set() and not self._stop_listening.is_set():
                try:
                    conn, _ = self.listener.accept()
                except socket.timeout:
                    continue
                except OSError:
                    return
                self._conns.append(conn)
                threading.Thread(target=self._serve, args=(conn,), daemon=True).start()
        finally:
            self.listener.close()
            self.closed_listening.set()

    def _serve(self, conn: socket.socket) -> None:
        from protocol.decoder import NEED_DATA, FrameReceived, HeaderReceived, StreamDecoder, StreamEnded
        from protocol.reply import Accept, check_header

        session = Session()
        self.sessions.append(session)
        decoder = StreamDecoder()
        try:
            if self.tls is not None:
                conn.settimeout(5)
                conn = self.tls.wrap_socket(conn, server_side=True)
            conn.settimeout(0.2)
            while not self._stop.is_set():
                try:
                    data = conn.recv(65536)
                except socket.timeout:
                    continue
                decoder.receive_data(data)
                while (event := decoder.next_event()) is not NEED_DATA:
                    if isinstance(event, HeaderReceived):
                        session.header = event.header
                        session.reply = self.reject or check_header(event.raw, self.fingerprint)
                        conn.sendall(session.reply.encode())
                        if not isinstance(session.reply, Accept):
                            return
                    elif isinstance(event, FrameReceived):
                        session.frames.append(event.raw)
                        if self.close_after is not None and len(session.frames) >= self.close_after:
                            conn.close()
                            self.stop_listening()
                            return
                    elif isinstance(event, StreamEnded):
                        return
                if not data:
                    return
        except OSError:
            pass
        finally:
            session.ended = True
            conn.close()

    def stop_listening(self) -> None:
        self._stop_listening.set()

    def close(self) -> None:
        self._stop.set()
        self.stop_listening()
        self.closed_listening.wait(2)
        for c in self._conns:
            try:
                c.close()
            except OSError:
                pass
        self._thread.join(timeout=2)
