"""Who may connect: the open-doors policy, the token on the session port, TLS, the preview's
token beyond loopback, and session names that never leave the output folder."""

from __future__ import annotations

import base64
import socket
import ssl
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.header import SessionHeader
from protocol.reply import Accept, Reject, RejectCode
from synthesizer.access import Access, OpenDoorRefused, http_authorized, is_loopback, refusal
from synthesizer.server import SynthesizerServer, run_in_thread
from synthesizer.session import output_paths, session_id_for

from synth_helpers import frames, read_reply, video_frame_count, wait_for

TOKEN = "a-shared-secret-of-the-tests-0123"


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("localhost", True), ("::1", True),
                                            ("127.8.9.10", True), ("0.0.0.0", False), ("", False), ("::", False),
                                            ("192.0.2.7", False)])
def test_is_loopback(host, loopback):
    assert is_loopback(host) is loopback


def test_refusal_names_what_is_open_and_what_to_add():
    line = refusal({"--listen": "0.0.0.0", "--preview": "127.0.0.1"}, Access())
    assert "--listen 0.0.0.0" in line and "--preview" not in line and "--token-file" in line and "\n" not in line
    assert refusal({"--listen": "0.0.0.0"}, Access(TOKEN)) is None
    assert refusal({"--listen": "127.0.0.1", "--preview": "localhost"}, Access()) is None


def test_http_authorization():
    basic = "Basic " + base64.b64encode(f"anyone:{TOKEN}".encode()).decode()
    assert http_authorized(TOKEN, basic) and http_authorized(TOKEN, f"Bearer {TOKEN}")
    assert http_authorized(None, None)  # no token required
    for header in (None, "", "Basic " + base64.b64encode(b"anyone:wrong").decode(), f"Bearer {TOKEN}x",
                   "Basic !!notbase64", "Basic " + base64.b64encode(TOKEN.encode()).decode(), f"Digest {TOKEN}"):
        assert not http_authorized(TOKEN, header), header


def _session(port: int, header: SessionHeader, tls: ssl.SSLContext | None = None):
    sock = socket.create_connection(("127.0.0.1", port), timeout=20)
    if tls is not None:
        sock = tls.wrap_socket(sock, server_hostname="localhost")
    sock.sendall(header.encode())
    return sock, read_reply(sock)


@pytest.fixture
def guarded(tmp_path, fingerprint, tls_certificate):
    """A server requiring TOKEN over TLS; yields (port, stop, out, client TLS context)."""
    cert, key = tls_certificate
    access = Access(TOKEN, Access.from_files(None, str(cert), str(key)).tls)
    port, stop = run_in_thread(tmp_path / "out", port=0, width=160, height=120, idle_timeout=2, handshake_timeout=2,
                               workers="thread", access=access)
    client = ssl.create_default_context(cafile=str(cert))
    yield port, stop, tmp_path / "out", client
    stop()


def test_the_token_is_checked_first_over_tls(guarded, fingerprint):
    port, stop, out, tls = guarded
    no_token = _session(port, SessionHeader(30, bytes(32)), tls)[1]  # wrong model too: AUTH says so first
    wrong = _session(port, SessionHeader(30, fingerprint, token="not-the-right-secret"), tls)[1]
    assert isinstance(no_token, Reject) and no_token.code == RejectCode.AUTH and "--token-file" in no_token.reason
    assert isinstance(wrong, Reject) and wrong.code == RejectCode.AUTH and TOKEN not in wrong.reason
    sock, reply = _session(port, SessionHeader(30, fingerprint, session_name="ok", token=TOKEN), tls)
    assert reply == Accept()
    sock.sendall(b"".join(frames(6)))
    sock.close()
    assert wait_for(lambda: len(stop.server.results) == 1)
    result = stop.server.results[0]
    assert result.ok and result.frames == 6 and video_frame_count(result.mp4) == 6


def test_a_plain_tcp_peer_gets_nothing_from_a_tls_server_and_it_serves_on(guarded, fingerprint):
    port, stop, out, tls = guarded
    with socket.create_connection(("127.0.0.1", port), timeout=10) as plain:
        plain.sendall(SessionHeader(30, fingerprint, token=TOKEN).encode())
        data = b""
        try:
            while chunk := plain.recv(4096):
                data += chunk
        except OSError:
            pass
    assert not data.startswith(b"9BYR")  # no ninebyte reply in clear text
    assert _session(port, SessionHeader(30, fingerprint, token=TOKEN), tls)[1] == Accept()


async def _start(tmp_path, **kwargs) -> SynthesizerServer:
    server = SynthesizerServer(tmp_path / "out", port=0, width=160, height=120, workers="thread", **kwargs)
    await server.start()
    return server


@pytest.mark.parametrize("where", [dict(host="0.0.0.0"), dict(host="127.0.0.1", preview_port=0, preview_host="0.0.0.0")])
def test_beyond_loopback_without_a_token_the_server_will_not_start(tmp_path, where):
    import asyncio
    with pytest.raises(OpenDoorRefused, match="--token-file"):
        asyncio.run(_start(tmp_path, **where))


def test_the_preview_asks_for_the_token_beyond_loopback_only(tmp_path):
    import asyncio

    async def probe(preview_host):
        server = await _start(tmp_path, host="127.0.0.1", preview_port=0, preview_host=preview_host,
                              access=Access(TOKEN))
        url = f"http://127.0.0.1:{server.preview_port}/sessions.json"
        try:
            return await asyncio.get_running_loop().run_in_executor(None, _http_statuses, url)
        finally:
            await server.close()

    assert asyncio.run(probe("0.0.0.0")) == (401, 'Basic realm="ninebyte", charset="UTF-8"', 200)
    assert asyncio.run(probe("127.0.0.1"))[0] == 200  # loopback: open, as the session port's policy


def _http_statuses(url: str):
    """(status without credentials, its WWW-Authenticate, status with the token as Basic password)."""
    try:
        urllib.request.urlopen(url, timeout=10)
        return 200, None, None
    except urllib.error.HTTPError as exc:
        first, challenge = exc.code, exc.headers.get("WWW-Authenticate")
    request = urllib.request.Request(url, headers={
        "Authorization": "Basic " + base64.b64encode(f"me:{TOKEN}".encode()).decode()})
    return first, challenge, urllib.request.urlopen(request, timeout=10).status


def test_the_cli_refuses_an_open_door_in_one_line(tmp_path, capsys):
    from synthesizer.__main__ import main
    assert main(["serve", "--listen", "0.0.0.0:0", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refusing to listen beyond loopback" in err[0] and "--token-file" in err[0]


@pytest.mark.parametrize("flag", ["--token-file", "--tls-cert"])
def test_the_cli_refuses_unusable_credentials_in_one_line(tmp_path, capsys, flag):
    from synthesizer.__main__ import main
    assert main(["serve", "--listen", "127.0.0.1:0", "--out", str(tmp_path / "out"), flag,
                 str(tmp_path / "absent")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "absent" in err[0] and "No such file" in err[0]


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.none(), st.text(max_size=200)), st.integers(0, 10**6))
def test_a_session_name_never_leaves_the_output_folder(name, counter):
    out = Path("/srv/ninebyte/out")
    sid = session_id_for(name, counter)
    assert sid and "/" not in sid and "\\" not in sid and "\x00" not in sid and sid not in (".", "..")
    for path in output_paths(out, sid):
        assert path.parent == out and path.resolve().parent == out.resolve()


def test_the_analyzer_client_streams_to_a_guarded_server_over_tls(guarded, fingerprint, tls_certificate):
    from analyzer.client import StreamClient
    from protocol.tls import client_context

    port, stop, out, _ = guarded
    header = SessionHeader(30, fingerprint, session_name="client", token=TOKEN).encode()
    client = StreamClient("localhost", port, header, tls=client_context(tls_certificate[0])).start()
    assert client.wait_streaming(20)
    for frame in frames(8):
        client.submit(frame)
    client.close()
    assert client.failure() is None
    assert wait_for(lambda: len(stop.server.results) == 1)
    assert stop.server.results[0].frames == client.stats.sent == 8


def test_the_browser_viewer_asks_for_the_token_when_given_one():
    from http import HTTPStatus

    from websockets.datastructures import Headers
    from websockets.http11 import Request, Response

    from synthesizer.web.server import WebViewer

    class Connection:  # what WebViewer._http uses of a websockets ServerConnection
        def respond(self, status: HTTPStatus, text: str) -> Response:
            return Response(status.value, status.phrase, Headers(), text.encode())

    viewer = WebViewer(b"glb", token=TOKEN)
    refused = viewer._http(Connection(), Request("/sessions.json", Headers()))
    assert refused.status_code == 401 and refused.headers["WWW-Authenticate"].startswith("Basic")
    basic = "Basic " + base64.b64encode(f"viewer:{TOKEN}".encode()).decode()
    allowed = viewer._http(Connection(), Request("/sessions.json", Headers({"Authorization": basic})))
    assert allowed.status_code == 200
    assert WebViewer(b"glb")._http(Connection(), Request("/sessions.json", Headers())).status_code == 200
