"""Loopback against a real TCP server: header check, frame counts, reconnect, reject."""

import socket
import threading

import pytest

from analyzer.client import StreamClient
from analyzer.daemon import Analyzer, AnalyzerConfig
from protocol.frame import FRAME_SIZE, encode_frame
from protocol.header import SessionHeader
from protocol.reply import Accept, Reject, RejectCode
from analyzer_helpers import asset, wait_for


def test_loopback_streams_every_frame(frame_server, model_and_fingerprint):
    server = frame_server()
    cfg = AnalyzerConfig(source=str(asset("single_face.mp4")), connect=f"127.0.0.1:{server.port}",
                         max_frames=30, quiet=True, session_name="loop", wait_connect_s=10)
    analyzer = Analyzer(cfg)
    stats = analyzer.run()
    assert analyzer.stream_failure is None
    assert wait_for(lambda: server.sessions and server.sessions[0].ended or
                    (server.sessions and len(server.sessions[0].frames) == stats["network"]["sent"]))
    session = server.sessions[0]
    assert isinstance(session.reply, Accept)
    assert session.header.session_name == "loop"
    assert session.header.model_fingerprint == model_and_fingerprint[1]
    assert all(len(f) == FRAME_SIZE for f in session.frames)
    net = stats["network"]
    assert net["connections"] == 1
    assert len(session.frames) == net["sent"]
    assert net["dropped_offline"] == 0  # --wait-connect: the session was up before the first frame
    assert net["sent"] + net["dropped"] == stats["frames"] == 30
    assert net["dropped"] == 0  # a local peer keeps up with 30 frames


@pytest.mark.parametrize("realtime", [False, True], ids=["file", "live"])
def test_a_file_s_session_opens_once_the_landmarker_has_tracked_a_frame(frame_server, monkeypatch, realtime):
    """A file's header goes out only after the landmarker has loaded and tracked the first frame, so
    the synthesizer's first frame follows its Accept: a landmarker slow to start on a busy machine is
    not an idle session (`synthesizer.stall`), and the file waits for the Accept, so no frame is lost.
    A live source (here a file paced with ``--realtime``) drops its frames until the Accept: its
    session opens before the first frame, to be there for it."""
    from analyzer.tracker import FaceTracker

    tracked, seen_at_connect = [], []
    landmark, connect = FaceTracker.landmark, StreamClient._connect

    def counting_landmark(self, *args, **kwargs):
        result = landmark(self, *args, **kwargs)
        tracked.append(1)
        return result

    def noting_connect(self):
        seen_at_connect.append(len(tracked))
        return connect(self)

    monkeypatch.setattr(FaceTracker, "landmark", counting_landmark)
    monkeypatch.setattr(StreamClient, "_connect", noting_connect)
    server = frame_server()
    cfg = AnalyzerConfig(source=str(asset("single_face.mp4")), connect=f"127.0.0.1:{server.port}",
                         max_frames=10, quiet=True, wait_connect_s=None if realtime else 10, realtime=realtime)
    analyzer = Analyzer(cfg)
    stats = analyzer.run()
    assert analyzer.stream_failure is None
    if realtime:
        assert seen_at_connect and seen_at_connect[0] == 0  # connected before the first frame was tracked
    else:
        assert seen_at_connect and seen_at_connect[0] >= 1  # tracked before the first connection
        assert stats["network"]["sent"] == 10 and stats["network"]["dropped_offline"] == 0  # and no frame lost


@pytest.mark.parametrize("peer", ["busy", "nobody"])
def test_a_session_that_reached_no_synthesizer_says_why(frame_server, peer):
    if peer == "busy":
        port = frame_server(reject=Reject(RejectCode.BUSY, "server full")).port
    else:
        port = _unused_port()
    cfg = AnalyzerConfig(source=str(asset("single_face.mp4")), connect=f"127.0.0.1:{port}", max_frames=5,
                         quiet=True, wait_connect_s=0.5, backoff_max_s=0.05)
    analyzer = Analyzer(cfg)
    stats = analyzer.run()
    assert stats["frames"] == 5 and stats["network"]["sent"] == 0  # analysed all the same
    assert analyzer.stream_failure.startswith("nothing was streamed")
    assert ("BUSY: server full" if peer == "busy" else "no synthesizer") in analyzer.stream_failure


def _unused_port() -> int:
    import socket

    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # a port nobody listens on (yet)
    return port


def _header(fingerprint):
    return SessionHeader(fps=30.0, model_fingerprint=fingerprint, session_name="unit").encode()


def test_client_reconnects_after_the_peer_restarts(frame_server, model_and_fingerprint):
    fingerprint = model_and_fingerprint[1]
    first = frame_server(close_after=5)
    port = first.port
    client = StreamClient("127.0.0.1", port, _header(fingerprint), backoff_initial_s=0.02, backoff_max_s=0.2).start()
    frame = encode_frame([1, 0, 0, 0, 0, 0], 0, 0, 0)
    stop = threading.Event()

    def produce():  # a capture loop: never waits for the network
        while not stop.is_set():
            client.submit(frame)
            stop.wait(0.005)

    producer = threading.Thread(target=produce, daemon=True)
    producer.start()
    try:
        assert wait_for(lambda: first.closed_listening.is_set(), 10)
        second = frame_server(port=port)  # same port, a fresh synthesizer
        assert wait_for(lambda: second.sessions and len(second.sessions[0].frames) >= 5, 10)
        assert second.sessions[0].header.session_name == "unit"  # a fresh header opened it
        assert isinstance(second.sessions[0].reply, Accept)
        assert client.stats.connections >= 2  # (the closing server may still take one more)
    finally:
        stop.set()
        producer.join()
        client.close()
    assert len(first.sessions[0].frames) == 5


def test_client_keeps_trying_while_nobody_listens(frame_server, model_and_fingerprint):
    port = _unused_port()
    client = StreamClient("127.0.0.1", port, _header(model_and_fingerprint[1]),
                          backoff_initial_s=0.02, backoff_max_s=0.1).start()
    try:
        for _ in range(20):
            client.submit(encode_frame([0, 1, 0, 0, 0, 0], 0, 0, 0))  # must not block
        assert wait_for(lambda: client.stats.attempts >= 3, 5)
        assert client.stats.dropped_offline == 20 and client.stats.sent == 0
        server = frame_server(port=port)
        assert wait_for(lambda: client.streaming.is_set(), 5)
        for _ in range(3):
            client.submit(encode_frame([0, 1, 0, 0, 0, 0], 0, 0, 0))
        assert wait_for(lambda: server.sessions and len(server.sessions[0].frames) == 3, 5)
    finally:
        client.close()


def test_outputs_unavailable_is_retried_until_the_synthesizer_can_open_them(frame_server, model_and_fingerprint):
    """OUTPUT_UNAVAILABLE is the server's state (a full disk may be freed), not this header's fault."""
    full = Reject(RejectCode.OUTPUT_UNAVAILABLE, "the synthesizer cannot open its outputs: No space left on device")
    server = frame_server(reject=full)
    client = StreamClient("127.0.0.1", server.port, _header(model_and_fingerprint[1]), backoff_initial_s=0.02,
                          backoff_max_s=0.1).start()
    try:
        assert wait_for(lambda: client.stats.attempts >= 3, 5)
        assert client.fatal is None and not client.streaming.is_set()
        assert client.failure().startswith("nothing was streamed") and "OUTPUT_UNAVAILABLE" in client.failure()
        server.reject = None  # room on the disk again
        assert wait_for(lambda: client.streaming.is_set(), 5)
    finally:
        client.close()
    assert client.failure() is None


def test_model_mismatch_is_fatal_for_the_connection(frame_server):
    server = frame_server()
    client = StreamClient("127.0.0.1", server.port, _header(b"\x01" * 32), backoff_initial_s=0.02).start()
    try:
        assert wait_for(lambda: client.fatal is not None, 5)
        assert "MODEL_MISMATCH" in client.fatal
        assert server.sessions[0].reply.code == RejectCode.MODEL_MISMATCH
        client.submit(encode_frame([1, 0, 0, 0, 0, 0], 0, 0, 0))  # ignored, no error
        # It does not retry the same header: a retry would come within 0.02-0.04 s (the backoff);
        # none comes in 1 s, 25 times that.
        assert not wait_for(lambda: len(server.sessions) > 1 or client.stats.attempts > 1, 1.0)
        assert len(server.sessions) == 1 and client.stats.attempts == 1
    finally:
        client.close()


def test_slow_network_drops_oldest_frames_not_the_capture_loop(model_and_fingerprint):
    """A synthesizer that accepts, then stops reading: the capture loop never blocks, the client
    keeps the newest frames and drops the oldest, and what arrives is in order and ends with the
    last frames submitted (real sockets; frame i is i as 9 big-endian bytes)."""
    header = _header(model_and_fingerprint[1])
    listener = socket.socket()
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a small window, inherited on accept
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    client = StreamClient("127.0.0.1", listener.getsockname()[1], header, queue_size=4).start()
    conn, _ = listener.accept()
    listener.close()
    received = bytearray()
    n = 200_000  # 1.8 MB: far more than the kernel holds for a peer that does not read
    try:
        conn.settimeout(10)
        while len(received) < len(header):
            received += conn.recv(len(header) - len(received))
        conn.sendall(Accept().encode())
        assert client.wait_streaming(5)
        capture = threading.Thread(target=lambda: [client.submit(i.to_bytes(9, "big")) for i in range(n)])
        capture.start()
        capture.join(60)
        assert not capture.is_alive()  # the stalled peer never held the capture loop
        assert client.stats.dropped > 0
        reader = threading.Thread(target=lambda: [received.extend(c) for c in iter(lambda: conn.recv(1 << 16), b"")])
        reader.start()  # the peer reads again; close() sends what is queued, then disconnects
        client.close()
        reader.join(10)
    finally:
        conn.close()
    body = bytes(received[len(header):])
    arrived = [int.from_bytes(body[k:k + 9], "big") for k in range(0, len(body), 9)]
    assert arrived == sorted(set(arrived)) and arrived[-4:] == list(range(n - 4, n))  # the newest survive
    assert len(arrived) == client.stats.sent and client.stats.sent + client.stats.dropped == n


def test_analyzer_resumes_with_a_fresh_header_after_the_synthesizer_restarts(frame_server):
    first = frame_server(close_after=5)
    port = first.port
    cfg = AnalyzerConfig(source=str(asset("single_face.mp4")), connect=f"127.0.0.1:{port}", realtime=True,
                         quiet=True, session_name="resume", wait_connect_s=10, backoff_max_s=0.2)
    analyzer = Analyzer(cfg)
    result = {}
    worker = threading.Thread(target=lambda: result.update(analyzer.run()), daemon=True)
    worker.start()
    try:
        assert wait_for(lambda: first.closed_listening.is_set(), 30)
        second = frame_server(port=port)
        assert wait_for(lambda: any(len(s.frames) > 0 for s in second.sessions), 30)
    finally:
        worker.join(timeout=60)
    assert not worker.is_alive()
    assert len(first.sessions[0].frames) == 5
    resumed = [s for s in second.sessions if s.frames]
    assert resumed[0].header.session_name == "resume"  # the new session opened with a header
    assert result["network"]["connections"] >= 2
    # The analysis never stopped: every frame of the clip went through the pipeline.
    assert result["frames"] + result["dropped_capture"] == 72


def test_token_and_tls_reach_the_synthesizer_and_the_recording_keeps_no_token(frame_server, tls_certificate,
                                                                               token_file, tmp_path):
    import ssl

    cert, key = tls_certificate
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.load_cert_chain(cert, key)
    server = frame_server(tls=context)
    path, token = token_file
    record = tmp_path / "session.nb"
    cfg = AnalyzerConfig(source=str(asset("single_face.mp4")), connect=f"localhost:{server.port}", max_frames=10,
                         quiet=True, wait_connect_s=10, token_file=str(path), tls_ca=str(cert), record=str(record))
    analyzer = Analyzer(cfg)
    stats = analyzer.run()
    assert analyzer.stream_failure is None
    assert wait_for(lambda: server.sessions and len(server.sessions[0].frames) == stats["network"]["sent"] > 0)
    assert server.sessions[0].header.token == token  # carried in the header, over TLS
    recording = record.read_bytes()
    assert token.encode() not in recording and len(recording) > 10 * FRAME_SIZE


def test_an_untrusted_certificate_stops_streaming_with_the_fix_named(frame_server, tls_certificate):
    import ssl

    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.load_cert_chain(*tls_certificate)
    server = frame_server(tls=context)
    cfg = AnalyzerConfig(source=str(asset("single_face.mp4")), connect=f"127.0.0.1:{server.port}", max_frames=3,
                         quiet=True, wait_connect_s=5, tls=True)  # the system's trust store: self-signed is refused
    analyzer = Analyzer(cfg)
    stats = analyzer.run()
    assert stats["frames"] == 3 and stats["network"]["sent"] == 0  # analysed all the same
    assert "certificate is not trusted" in analyzer.stream_failure and "--tls-ca" in analyzer.stream_failure
    assert not any(s.header for s in server.sessions)  # no header (no token) left the analyzer


def test_an_unusable_token_file_fails_before_anything_opens(tmp_path):
    from analyzer.errors import ConfigError

    short = tmp_path / "short.token"
    short.write_text("abc\n")
    record = tmp_path / "never.nb"
    cfg = AnalyzerConfig(source=str(asset("single_face.mp4")), connect="127.0.0.1:9", token_file=str(short),
                         record=str(record), quiet=True)
    with pytest.raises(ConfigError, match="at least 16 characters"):
        Analyzer(cfg).run()
    assert not record.exists()


def test_backoff_doubles_to_its_cap_restarts_after_a_streamed_session_and_ends_on_a_refusal():
    from analyzer.client import Backoff, Outcome

    backoff = Backoff(0.1, 0.35)
    assert [backoff.after(Outcome.UNREACHABLE) for _ in range(4)] == [0.1, 0.2, 0.35, 0.35]
    assert backoff.after(Outcome.BUSY) == 0.35 and backoff.after(Outcome.LOST) == 0.35
    assert backoff.after(Outcome.ENDED) == 0.0  # it was there: at once, and from the start again
    assert backoff.after(Outcome.UNREACHABLE) == 0.1
    assert backoff.after(Outcome.REFUSED) is None and backoff.after(Outcome.CLOSED) is None
