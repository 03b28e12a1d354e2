"""Helpers for the synthesizer tests: polling, frames, a client, counting video frames."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np

from protocol.frame import encode_frame
from protocol.header import SessionHeader
from protocol.decoder import NEED_DATA, ReplyDecoder, StreamEnded
from protocol.errors import RemoteProtocolError


def wait_for(predicate, timeout: float = 20.0, interval: float = 0.01) -> bool:
    """Poll until predicate() is true or the deadline passes (no fixed sleeps)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())


def frames(n: int, yaw_step: float = 2.0) -> list[bytes]:
    """n encoded frames: neutral -> happiness apex while the head turns."""
    out = []
    for i in range(n):
        t = i / max(n - 1, 1)
        p = np.array([t, 0, 0, 0, 0, 0]) + (1 - t) / 6
        out.append(encode_frame(p, yaw=(i - n / 2) * yaw_step, pitch=0.0, roll=0.0))
    return out


def open_session(port: int, fingerprint: bytes, name: str = "test") -> tuple[socket.socket, object]:
    """Connect, send a header, return (socket, the server's reply)."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=20)
    sock.sendall(SessionHeader(30.0, fingerprint, session_name=name).encode())
    return sock, read_reply(sock)


def read_reply(sock: socket.socket):
    """The server's reply (Accept or Reject), read with the protocol's own decoder; a server that
    closes before replying is a `RemoteProtocolError`."""
    decoder = ReplyDecoder()
    while (reply := decoder.next_event()) is NEED_DATA:
        decoder.receive_data(sock.recv(2048))
    if isinstance(reply, StreamEnded):
        raise RemoteProtocolError(reply.truncated_bytes, "the server closed the connection before its reply")
    return reply


def video_frame_count(path: Path) -> int:
    """Frames actually decodable from a video file (0 if it does not open)."""
    import cv2
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.isOpened():
        ok, _ = cap.read()
        if not ok:
            break
        n += 1
    cap.release()
    return n
