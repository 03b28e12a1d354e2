"""A session as the lab's clients stream it to a synthesizer: open it (header, then the server's
reply read with the protocol's own decoder) and send frames on a schedule.

One pacing loop for every bench and probe: frame i leaves at start + i / fps (a schedule, not a
sleep after each send, so a slow send is caught up and the rate stays the session's).  What each
caller needs beside the frames (when each left, the largest gap between sends) it takes from
``on_sent``.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Sequence

from protocol.decoder import NEED_DATA, ReplyDecoder, StreamEnded
from protocol.header import SessionHeader


def open_session(port: int, fingerprint: bytes, name: str, fps: float = 30.0, timeout: float = 10.0):
    """Connect to 127.0.0.1:``port`` and send a header: (socket, reply), the reply `Accept` or a
    `Reject`, None if the server closed before replying."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.sendall(SessionHeader(fps, fingerprint, session_name=name).encode())
    decoder = ReplyDecoder()
    while (reply := decoder.next_event()) is NEED_DATA:
        decoder.receive_data(sock.recv(2048))  # b"": the server closed, and the decoder says so
    return sock, None if isinstance(reply, StreamEnded) else reply


def send_paced(sock: socket.socket, frames: Sequence[bytes] | Callable[[int], bytes], count: int,
               fps: float = 30.0, stop: threading.Event | None = None,
               on_sent: Callable[[int], None] | None = None) -> int:
    """Send ``count`` frames at ``fps``; the frames sent (fewer if ``stop`` is set, seen as each
    frame is due, or if the peer goes).

    ``frames``: frame i is ``frames[i % len(frames)]``, or ``frames(i)`` for a callable.
    ``on_sent(i)`` runs just after frame i has left.
    """
    frame = frames if callable(frames) else (lambda i: frames[i % len(frames)])
    start = time.perf_counter()
    for i in range(count):
        delay = start + i / fps - time.perf_counter()
        if delay > 0:
            time.sleep(delay)  # not stop.wait: the probes' pace figures were measured with sleep's timing
        if stop is not None and stop.is_set():
            return i
        try:
            sock.sendall(frame(i))
        except OSError:
            return i
        if on_sent is not None:
            on_sent(i)
    return count
