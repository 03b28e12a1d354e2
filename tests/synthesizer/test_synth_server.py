"""Sessions over real sockets (127.0.0.1, port 0): playable MP4s with one frame per received
frame, FAP CSVs, rejections with reasons, malformed and vanished peers, concurrency."""

from __future__ import annotations

import csv
import logging
import re
import socket
import struct

import pytest

from protocol.frame import FRAME_SIZE
from protocol.header import SessionHeader
from protocol.reply import Accept, Reject, RejectCode
from synthesizer.sinks import FAP_COLUMNS

from synth_helpers import frames, open_session, read_reply, video_frame_count, wait_for


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _finished(stop, n):
    return wait_for(lambda: len(stop.server.results) >= n)


@pytest.mark.parametrize("server", ["thread", "process"], indirect=True)
def test_a_session_renders_one_video_frame_per_received_frame(server, fingerprint):
    port, stop, out = server
    sock, reply = open_session(port, fingerprint, name="alice/../x")
    assert reply == Accept()
    sent = frames(12)
    sock.sendall(b"".join(sent))
    sock.close()
    assert _finished(stop, 1)
    result = stop.server.results[0]
    assert result.ok and result.frames == 12, result.reason
    assert "/" not in result.session_id and result.session_id.endswith("alice_.._x")
    assert result.mp4.parent == out and result.mp4.name == f"{result.session_id}.mp4"
    assert video_frame_count(result.mp4) == 12
    rows = _rows(result.csv)
    assert len(rows) == 12
    assert [int(r["frame"]) for r in rows] == list(range(12))
    assert set(FAP_COLUMNS) <= set(rows[0]) and {"fap_41", "fap_42", "amp_5_", "p_happiness", "yaw"} <= set(rows[0])
    # neutral first, happiness apex last: the smile FAPs (incl. the inferred cheeks) grow
    assert float(rows[-1]["fap_59"]) > float(rows[0]["fap_59"]) + 100
    assert float(rows[-1]["fap_41"]) > float(rows[0]["fap_41"]) + 50
    assert float(rows[-1]["p_happiness"]) == pytest.approx(1.0, abs=0.01)
    stats = stop()
    assert stats["frames"] == 12 and stats["fps"] > 0
    # the start a caller waits for: opening the outputs, then the first frame drawn and written
    assert 0 < result.start_ms and stats["sessions"][0]["start_ms"] == round(result.start_ms, 1)
    assert set(stats["stage_ms"]) == {"decode", "bn", "deform", "render", "write"}
    assert all(v > 0 for v in stats["stage_ms"].values())


def test_a_model_mismatch_is_rejected_with_the_reason(server, fingerprint):
    port, stop, out = server
    other = bytes(b ^ 0xFF for b in fingerprint)
    sock, reply = open_session(port, other)
    assert isinstance(reply, Reject) and reply.code == RejectCode.MODEL_MISMATCH
    assert "fingerprint" in reply.reason
    sock.settimeout(5)
    assert sock.recv(10) == b""  # and the server hangs up
    sock.close()
    assert not list(out.glob("*.mp4"))


def test_garbage_instead_of_a_header_is_rejected(server):
    port, stop, out = server
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    sock.sendall(b"GET / HTTP/1.1\r\n\r\n")
    reply = read_reply(sock)
    assert isinstance(reply, Reject) and reply.code == RejectCode.BAD_MAGIC
    sock.close()


def test_a_burst_of_bad_headers_is_each_rejected_but_logged_once_with_a_count(server, caplog):
    port, stop, out = server
    with caplog.at_level(logging.WARNING, "synthesizer"):
        for _ in range(20):
            sock = socket.create_connection(("127.0.0.1", port), timeout=10)
            sock.sendall(b"GET / HTTP/1.1\r\n\r\n")
            reply = read_reply(sock)
            assert isinstance(reply, Reject) and reply.code == RejectCode.BAD_MAGIC  # each one answered
            sock.close()
        stop()  # the server's close reports what it held back
    lines = [r.getMessage() for r in caplog.records if "bad magic" in r.getMessage() or "more refusals" in r.getMessage()]
    held = sum(int(n) for line in lines for n in re.findall(r"(\d+) more (?:like it|refusals)", line))
    assert 2 <= len(lines) <= 4 and sum("bad magic" in line for line in lines) + held == 20, lines


@pytest.mark.parametrize("server", ["thread", "process"], indirect=True)
def test_a_malformed_frame_ends_that_session_only_and_leaves_a_playable_video(server, fingerprint):
    port, stop, out = server
    bad, reply_bad = open_session(port, fingerprint, name="bad")
    good, reply_good = open_session(port, fingerprint, name="good")
    assert reply_bad == reply_good == Accept()
    bad.sendall(b"".join(frames(5)))
    broken = bytes([100, 100, 100, 0, 0, 0]) + struct.pack("<3b", 0, 0, 0)  # sums to 300, not 255
    assert len(broken) == FRAME_SIZE
    bad.sendall(broken + b"".join(frames(3)))
    assert wait_for(lambda: any(r.session_id.endswith("bad") for r in stop.server.results))
    # the other session carries on meanwhile
    good.sendall(b"".join(frames(7)))
    good.close()
    assert _finished(stop, 2)
    by_name = {r.session_id.rsplit("-", 1)[-1]: r for r in stop.server.results}
    b, g = by_name["bad"], by_name["good"]
    assert not b.ok and "malformed" in b.reason and "255" in b.reason
    assert b.frames == 5 and video_frame_count(b.mp4) == 5 and len(_rows(b.csv)) == 5
    assert g.ok and g.frames == 7 and video_frame_count(g.mp4) == 7
    bad.close()


@pytest.mark.parametrize("server", ["thread", "process"], indirect=True)
def test_a_vanished_peer_leaves_playable_outputs(server, fingerprint):
    port, stop, out = server
    sock, reply = open_session(port, fingerprint, name="gone")
    assert reply == Accept()
    sock.sendall(b"".join(frames(6)) + frames(1)[0][:4])  # then half a frame, then a reset
    # (a reset discards what the server has not read yet, so let it take the 6 frames first)
    assert wait_for(lambda: [sum(1 for _ in open(p)) for p in out.glob("*.faps.csv")] == [7])
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()  # RST: the peer is gone without a goodbye
    assert _finished(stop, 1)
    r = stop.server.results[0]
    assert r.frames == 6 and video_frame_count(r.mp4) == 6
    assert not r.ok and "vanished" in r.reason


def test_a_stalled_peer_times_out(server, fingerprint):
    port, stop, out = server
    sock, reply = open_session(port, fingerprint, name="stall")
    sock.sendall(b"".join(frames(3)))
    assert _finished(stop, 1)  # idle timeout is 1.5 s in the fixture
    r = stop.server.results[0]
    assert not r.ok and "idle" in r.reason and r.frames == 3 and video_frame_count(r.mp4) == 3
    sock.close()


def test_shutdown_closes_live_sessions_with_playable_outputs(server, fingerprint):
    port, stop, out = server
    sock, reply = open_session(port, fingerprint, name="live")
    sock.sendall(b"".join(frames(4)))
    assert wait_for(lambda: len(list(out.glob("*.faps.csv"))) == 1)
    csv_path = next(out.glob("*.faps.csv"))
    assert wait_for(lambda: sum(1 for _ in open(csv_path)) == 5)  # header + the 4 frames rendered
    stop()  # the session is still open: the server ends it
    r = stop.server.results[0]
    assert "shut down" in r.reason
    assert video_frame_count(r.mp4) == r.frames == len(_rows(r.csv))
    assert r.frames == 4
    sock.close()


@pytest.mark.parametrize("server", ["process"], indirect=True)
def test_a_dead_render_worker_ends_its_sessions_and_is_replaced(server, fingerprint):
    import os
    import signal
    port, stop, out = server
    sock, _ = open_session(port, fingerprint, name="doomed")
    sock.sendall(b"".join(frames(3)))
    assert wait_for(lambda: [sum(1 for _ in open(p)) for p in out.glob("*.faps.csv")] == [4])
    pool = stop.server.pool
    serving = [w for w in pool.workers if any(sid.endswith("doomed") for sid in w.sessions)]
    assert len(serving) == 1 and serving[0].pid in pool.pids()
    os.kill(serving[0].pid, signal.SIGKILL)
    assert _finished(stop, 1)
    r = stop.server.results[0]
    assert not r.ok and r.reason.startswith("render worker died") and "SIGKILL" in r.reason, r.reason
    sock.close()
    # a fresh worker takes its place, and the next session is served as usual
    assert wait_for(lambda: pool.replaced == 1 and len(pool.pids()) == pool.size)
    assert serving[0].pid not in pool.pids()
    again, reply = open_session(port, fingerprint, name="after")
    assert reply == Accept()
    again.sendall(b"".join(frames(2)))
    again.close()
    assert _finished(stop, 2)
    assert stop.server.results[1].ok and video_frame_count(stop.server.results[1].mp4) == 2


@pytest.mark.parametrize("server", ["process"], indirect=True)
def test_shutdown_renders_what_has_already_arrived(server, fingerprint):
    port, stop, out = server
    sock, _ = open_session(port, fingerprint, name="drain")
    sock.sendall(b"".join(frames(20)))
    sock.close()
    stats = stop()  # at once: the render process has barely started
    r = stop.server.results[0]
    assert r.frames == 20 and stats["frames"] == 20, r.reason
    assert video_frame_count(r.mp4) == 20


def test_outputs_that_cannot_be_opened_are_rejected_with_a_reason_before_any_frame(tmp_path, fingerprint):
    from synthesizer.server import run_in_thread
    blocker = tmp_path / "file"
    blocker.write_text("")
    port, stop = run_in_thread(tmp_path / "out", port=0, width=160, height=120, workers="thread",
                               frames_dir=blocker / "pngs")  # PNGs cannot go under a file
    try:
        sock, reply = open_session(port, fingerprint, name="nowhere")
        assert isinstance(reply, Reject) and reply.code == RejectCode.OUTPUT_UNAVAILABLE, reply
        assert "cannot open its outputs" in reply.reason and "pngs" in reply.reason
        sock.settimeout(10)
        assert sock.recv(10) == b""  # the server hangs up
        sock.close()
        assert wait_for(lambda: stop.server.results)
        r = stop.server.results[0]
        assert not r.ok and "could not open outputs" in r.reason
        assert stop.server._live == 0  # the refused session gave its slot back
    finally:
        stop()


def _silent(port):
    return socket.create_connection(("127.0.0.1", port), timeout=10)


def test_pending_handshakes_take_no_session_slot_and_busy_is_answered(tmp_path, fingerprint):
    from synthesizer.server import run_in_thread
    port, stop = run_in_thread(tmp_path / "out", port=0, width=160, height=120, workers="thread",
                               max_sessions=2, handshake_timeout=20)
    quiet = [_silent(port) for _ in range(3)]  # connected, no header yet
    socks = []
    try:
        assert wait_for(lambda: len(stop.server._tasks) == 3)
        for name in ("first", "second"):
            sock, reply = open_session(port, fingerprint, name=name)
            socks.append(sock)
            assert reply == Accept(), reply  # the 3 pending handshakes did not fill the 2 slots
        sock, reply = open_session(port, fingerprint, name="third")
        socks.append(sock)
        assert isinstance(reply, Reject) and reply.code == RejectCode.BUSY and "limit" in reply.reason
    finally:
        for s in quiet + socks:
            s.close()
        stop()


def test_a_silent_connection_is_closed_at_the_handshake_timeout(server):
    port, stop, out = server
    sock = _silent(port)
    sock.settimeout(10)
    assert sock.recv(10) == b""  # 1.5 s in the fixture: closed without a reply
    sock.close()
    assert not stop.server.results and not list(out.glob("*.mp4"))


@pytest.mark.parametrize("server", ["process"], indirect=True)
def test_a_handshake_abandoned_before_the_reply_leaves_no_files(server, fingerprint):
    """A peer that gives up waiting for the reply (an analyzer past its reply timeout) and goes: the
    session the server opened for it has no frame, so no empty video or CSV is left behind."""
    port, stop, out = server
    sock = socket.create_connection(("127.0.0.1", port), timeout=20)
    sock.sendall(SessionHeader(30.0, fingerprint, session_name="gave_up").encode())
    sock.close()  # without reading the reply
    assert _finished(stop, 1)
    r = stop.server.results[0]
    assert r.frames == 0 and r.mp4 is None and r.csv is None, r.reason
    assert not list(out.iterdir())


def test_outputs_the_worker_opens_too_late_are_refused_then_closed_and_removed(tmp_path, fingerprint, monkeypatch):
    """A worker that opens a session's outputs after the server's deadline: the session is refused
    (OUTPUT_UNAVAILABLE, so the analyzer retries) and what the worker opens late is closed and removed,
    not left open on the worker for ever."""
    import time
    from synthesizer import session_rendering
    from synthesizer.engine import RenderEngine
    from synthesizer.server import run_in_thread

    opens = RenderEngine.open

    def late_open(self, sid, spec):
        time.sleep(1.0)
        return opens(self, sid, spec)

    monkeypatch.setattr(RenderEngine, "open", late_open)
    monkeypatch.setattr(session_rendering, "OPEN_TIMEOUT", 0.2)
    port, stop = run_in_thread(tmp_path / "out", port=0, width=160, height=120, workers="thread")
    try:
        sock, reply = open_session(port, fingerprint, name="late")
        assert isinstance(reply, Reject) and reply.code == RejectCode.OUTPUT_UNAVAILABLE, reply
        assert "did not answer" in reply.reason
        sock.close()
        worker = stop.server.pool.workers[0]
        assert wait_for(lambda: worker.load == 0 and not list((tmp_path / "out").iterdir()), 20)
    finally:
        stop()


def test_a_peer_slow_to_send_its_first_frame_is_not_stalled(tmp_path, fingerprint):
    """The stall meter runs from the first frame: a sender still starting (an analyzer loading its
    landmarker on a busy machine) for longer than the stall window is left to the idle timeout."""
    import time
    from synthesizer.server import run_in_thread
    port, stop = run_in_thread(tmp_path / "out", port=0, width=160, height=120, workers="thread",
                               idle_timeout=5, stall_window=1.0)
    try:
        sock, reply = open_session(port, fingerprint, name="late")  # declares 30 fps
        assert reply == Accept()
        time.sleep(2.5)  # the peer's own start-up: two and a half stall windows, half the idle timeout
        for frame in frames(30):
            sock.sendall(frame)
            time.sleep(1 / 30)  # then at its declared rate
        sock.close()
        assert wait_for(lambda: stop.server.results, 20)
        r = stop.server.results[0]
        assert r.ok and r.frames == 30, r.reason
        assert video_frame_count(r.mp4) == 30
    finally:
        stop()


def test_a_peer_far_below_its_declared_rate_ends_as_stalled(tmp_path, fingerprint):
    import time
    from synthesizer.server import run_in_thread
    port, stop = run_in_thread(tmp_path / "out", port=0, width=160, height=120, workers="thread",
                               idle_timeout=5, stall_window=1.0)
    try:
        sock, reply = open_session(port, fingerprint, name="drip")  # declares 30 fps
        assert reply == Accept()
        started = time.monotonic()
        drip = frames(20)
        sent = 0
        while not stop.server.results and time.monotonic() - started < 10:
            try:
                sock.sendall(drip[sent % 20])  # one frame every 0.6 s: 5% of 30 fps, never idle
            except OSError:
                break
            sent += 1
            time.sleep(0.6)  # the client's (deliberately slow) pace, not a wait for the server
        assert wait_for(lambda: stop.server.results, 5)
        r = stop.server.results[0]
        assert not r.ok and r.reason.startswith("stalled") and "30 fps" in r.reason, r.reason
        assert time.monotonic() - started < 4
        assert video_frame_count(r.mp4) == r.frames >= 1
        sock.close()
    finally:
        stop()
