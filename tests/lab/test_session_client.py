"""The lab's sessions against a real socket on 127.0.0.1: opening one (`lab.session_client.open_session`),
keeping its pace (`send_paced`), and the reliability probes' paced session streamed by a process of
its own (`PacedSender`)."""

import socket
import threading
import time

from protocol.frame import FRAME_SIZE
from protocol.header import SessionHeader, parse_header
from protocol.reply import Accept, Reject, RejectCode

from lab.evaluation.reliability.paced_sender import PacedSender
from lab.session_client import open_session, send_paced


class OneSessionListener(threading.Thread):
    """Accepts one connection on 127.0.0.1, reads its header, answers ``reply`` (None: hangs up
    instead), keeps the bytes that follow; with ``hang_up_after``, closes once that many frames came."""

    def __init__(self, reply, hang_up_after: int | None = None):
        super().__init__(daemon=True)
        self.reply, self.hang_up_after, self.frames, self.header, self.data = reply, hang_up_after, 0, None, b""
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]

    def run(self) -> None:
        conn, _ = self.sock.accept()
        with conn:
            data = b""
            while (parsed := parse_header(data)) is None:
                data += conn.recv(4096)
            self.header, end = parsed
            if self.reply is None:
                return
            conn.sendall(self.reply.encode())
            if not isinstance(self.reply, Accept):
                return
            data = data[end:]
            while (self.hang_up_after is None or len(data) < self.hang_up_after * FRAME_SIZE) and (chunk := conn.recv(4096)):
                data += chunk
            self.data = data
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


def _frame(i: int) -> bytes:
    return bytes([i % 256]) * FRAME_SIZE


def test_open_session_gives_the_servers_answer():
    for answer in (Accept(), Reject(RejectCode.MODEL_MISMATCH, "another model")):
        listener = OneSessionListener(answer)
        listener.start()
        sock, reply = open_session(listener.port, bytes(32), "asker", fps=25.0)
        sock.close()
        listener.join(10)
        assert reply == answer
        assert listener.header.session_name == "asker" and listener.header.fps == 25.0


def test_open_session_says_none_when_the_server_hangs_up_before_answering():
    listener = OneSessionListener(None)
    listener.start()
    sock, reply = open_session(listener.port, bytes(32), "asker")
    sock.close()
    assert reply is None


def test_send_paced_sends_every_frame_in_order_on_its_schedule():
    listener = OneSessionListener(Accept())
    listener.start()
    sock, _ = open_session(listener.port, bytes(32), "paced")
    frames = [_frame(i) for i in range(4)]  # a sequence is cycled
    noted: list[tuple[int, float]] = []
    t0 = time.perf_counter()
    sent = send_paced(sock, frames, 10, fps=50.0, on_sent=lambda i: noted.append((i, time.perf_counter() - t0)))
    sock.close()
    listener.join(10)
    assert sent == 10 and listener.data == b"".join(frames[i % 4] for i in range(10))
    assert [i for i, _ in noted] == list(range(10))
    for i, at in noted:
        assert at >= i / 50.0 - 0.002  # never ahead of its schedule (a send is never early)
    assert noted[-1][1] < 9 / 50.0 + 1.0


def test_send_paced_stops_when_told():
    listener = OneSessionListener(Accept())
    listener.start()
    sock, _ = open_session(listener.port, bytes(32), "paced")
    stop = threading.Event()

    def told_after_the_second(i: int) -> None:  # told at once, not by a timer racing the schedule
        if i == 1:
            stop.set()

    t0 = time.monotonic()
    sent = send_paced(sock, _frame, 10, fps=5.0, stop=stop, on_sent=told_after_the_second)  # a frame each 0.2 s
    elapsed = time.monotonic() - t0
    sock.close()
    listener.join(10)
    assert sent == 2 and listener.data == _frame(0) + _frame(1)
    assert 0.4 - 0.01 <= elapsed < 0.4 + 1.0  # seen when the third frame fell due, not before


def test_send_paced_counts_what_left_when_the_peer_vanishes():
    listener = OneSessionListener(Accept(), hang_up_after=3)
    listener.start()
    sock, _ = open_session(listener.port, bytes(32), "paced")
    sent = send_paced(sock, _frame, 10_000, fps=1000.0)  # no error raised: the frames sent are the answer
    sock.close()
    listener.join(10)
    assert 3 <= sent < 10_000 and listener.frames == 3
