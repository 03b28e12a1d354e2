"""The reliability probes' paced session, streamed by a process of its own, against a real socket."""

import socket
import threading
import time

from protocol.frame import FRAME_SIZE
from protocol.header import SessionHeader, parse_header
from protocol.reply import Accept, Reject, RejectCode

from lab.evaluation.reliability.paced_sender import PacedSender


class OneSessionListener(threading.Thread):
    """Accepts one connection on 127.0.0.1, reads its header, answers ``reply``, counts the frames."""

    def __init__(self, reply):
        super().__init__(daemon=True)
        self.reply, self.frames, self.header = reply, 0, None
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]

    def run(self) -> None:
        conn, _ = self.sock.accept()
        with conn:
            data = b""
            while (parsed := parse_header(data)) is None:
                data += conn.recv(4096)
            self.header, end = parsed
            conn.sendall(self.reply.encode())
            if not isinstance(self.reply, Accept):
                return
            data = data[end:]
            while chunk := conn.recv(4096):
                data += chunk
            self.frames = len(data) // FRAME_SIZE


def _spin(until: float) -> None:
    while time.monotonic() < until:
        pass


def test_the_paced_sender_keeps_its_pace_beside_busy_threads():
    listener = OneSessionListener(Accept())
    listener.start()
    sender = PacedSender(listener.port, bytes(32), name="paced")
    assert sender.start() == Accept()
    until = time.monotonic() + 1.5
    hogs = [threading.Thread(target=_spin, args=(until,)) for _ in range(8)]  # the probe's own load
    for h in hogs:
        h.start()
    for h in hogs:
        h.join()
    sent, largest_gap_ms = sender.stop()
    listener.join(10)
    assert listener.header.session_name == "paced" and listener.header.fps == 30.0
    assert listener.frames == sent and 30 <= sent <= 90  # about 1.5 s at 30 fps, each frame delivered
    assert 1000 / 30 - 5 < largest_gap_ms < 1000  # measured between real sends


def test_a_refused_paced_session_is_reported_and_nothing_is_sent():
    listener = OneSessionListener(Reject(RejectCode.BUSY, "full"))
    listener.start()
    sender = PacedSender(listener.port, bytes(32))
    assert sender.start() == Reject(RejectCode.BUSY, "full")
    assert sender.stop() == (0, 0.0)


def test_no_server_is_said_at_once():
    free = socket.create_server(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()  # nothing listens there now
    sender = PacedSender(port, bytes(32))
    t0 = time.monotonic()
    reply = sender.start()
    assert isinstance(reply, str) and "ConnectionRefusedError" in reply and time.monotonic() - t0 < 30
    assert sender.stop() == (0, 0.0)
