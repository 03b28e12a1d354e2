"""Admission over real sockets: the session limit answers BUSY and frees with the session; a peer
that never completes its header is hung up on after the handshake timeout, and does not keep the
place.  (Behaviour the server must keep whatever its insides look like: no internals are read.)"""

from __future__ import annotations

import socket

import pytest

from protocol.header import SessionHeader
from protocol.reply import Accept, Reject, RejectCode
from synthesizer.server import run_in_thread

from synth_helpers import frames, open_session, wait_for


@pytest.fixture
def one_place(tmp_path):
    """A server with room for one session; handshake 0.5 s, idle 30 s (so the two cannot be confused)."""
    out = tmp_path / "out"
    port, stop = run_in_thread(out, port=0, width=160, height=120, max_sessions=1, workers="thread",
                               handshake_timeout=0.5, idle_timeout=30.0)
    yield port, out
    stop()


def _hung_up(sock: socket.socket) -> bool:
    sock.settimeout(10)  # well under the idle timeout: only the handshake timeout can end it in time
    try:
        return sock.recv(64) == b""
    finally:
        sock.close()


def test_a_full_server_answers_busy_and_frees_the_place_when_the_session_ends(one_place, fingerprint):
    port, out = one_place
    first, reply = open_session(port, fingerprint, name="first")
    assert reply == Accept()
    second, reply = open_session(port, fingerprint, name="second")
    assert isinstance(reply, Reject) and reply.code == RejectCode.BUSY
    assert "session limit" in reply.reason
    assert _hung_up(second)
    first.sendall(b"".join(frames(3)))
    first.close()

    def accepted() -> bool:  # while the first is still closing, BUSY is a fair answer
        sock, answer = open_session(port, fingerprint, name="third")
        sock.close()
        return answer == Accept()

    assert wait_for(accepted, 20, interval=0.1)
    names = sorted(p.stem for p in out.glob("*.mp4"))
    assert any(n.endswith("first") for n in names) and not any(n.endswith("second") for n in names)


@pytest.mark.parametrize("sent", ["nothing", "half a header"])
def test_a_peer_that_never_completes_its_header_is_hung_up_on(one_place, fingerprint, sent):
    port, out = one_place
    staller = socket.create_connection(("127.0.0.1", port), timeout=10)
    if sent == "half a header":
        raw = SessionHeader(30.0, fingerprint, session_name="slow").encode()
        staller.sendall(raw[: len(raw) // 2])
    assert _hung_up(staller)  # no reply: the connection is closed
    session, reply = open_session(port, fingerprint, name="next")  # the staller no longer holds the place
    assert reply == Accept()
    session.close()
    assert not any(p.stem.endswith("slow") for p in out.glob("*.mp4"))
