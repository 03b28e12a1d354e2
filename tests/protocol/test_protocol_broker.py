"""protocol.broker: session ids, the session subject's messages, the broker's URL, the client options."""

from __future__ import annotations

import ssl

import pytest

from protocol.broker import (MAX_FRAMES_PER_MESSAGE, EndMessage, FramesMessage, HeaderMessage, SessionSubjects,
                             check_session_id, client_options, decode_count, encode_count, encode_end, encode_frames,
                             fatal_connect_error, new_session_id, parse_broker_url, parse_session_message,
                             session_id_of)
from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.header import SessionHeader


def test_session_ids_are_fresh_safe_subject_tokens():
    ids = {new_session_id("my clip.v2 / ../etc") for _ in range(200)}
    assert len(ids) == 200
    for sid in ids:
        assert check_session_id(sid) == sid and "." not in sid and "/" not in sid
        assert "my_clip_v2_etc" in sid
    assert check_session_id(new_session_id(None))
    s = SessionSubjects("abc-1")
    assert (s.announce, s.session, s.renderer, s.publisher) == (
        "ninebyte.announce.abc-1", "ninebyte.session.abc-1", "ninebyte.renderer.abc-1", "ninebyte.publisher.abc-1")
    assert session_id_of("ninebyte.announce.abc-1") == "abc-1"


@pytest.mark.parametrize("bad", ["", "a.b", "a*", ">", "a b", "x" * 97, "é", None, "../x", "a/b"])
def test_a_session_id_that_could_escape_its_subject_or_folder_is_refused(bad):
    with pytest.raises(RemoteProtocolError):
        check_session_id(bad)
    if isinstance(bad, str):
        with pytest.raises(RemoteProtocolError):
            session_id_of(f"ninebyte.announce.{bad}")


def test_messages_round_trip_and_are_told_apart_by_their_first_byte(model):
    header = SessionHeader(30.0, model.fingerprint, session_name="s").encode()
    frames = bytes(range(9)) * 3
    assert parse_session_message(header, 9) == HeaderMessage(header)
    assert parse_session_message(encode_frames(7, frames), 9) == FramesMessage(7, frames, 3)
    assert parse_session_message(encode_end("done"), 9) == EndMessage("done")
    # the 9-byte frame's first byte is never mistaken: frames always travel in an 'F' message
    assert parse_session_message(encode_frames(0x54594239, frames), 9).first == 0x54594239


@pytest.mark.parametrize("payload", [b"", b"X123", b"F\x00\x00", b"F\x00\x00\x00\x00", b"F\x00\x00\x00\x00" + bytes(10)])
def test_anything_else_is_the_peer_s_fault(payload):
    with pytest.raises(RemoteProtocolError):
        parse_session_message(payload, 9)


def test_a_batch_is_capped():
    with pytest.raises(RemoteProtocolError):
        parse_session_message(encode_frames(0, bytes(9 * (MAX_FRAMES_PER_MESSAGE + 1))), 9)
    with pytest.raises(LocalProtocolError):
        encode_frames(0, b"")
    with pytest.raises(LocalProtocolError):
        encode_frames(1 << 32, bytes(9))


def test_counts():
    assert decode_count(encode_count(12345)) == 12345
    assert decode_count(b"") is None


@pytest.mark.parametrize("text, shown, port, tls, creds", [
    ("nats://127.0.0.1:4222", "nats://127.0.0.1:4222", 4222, False, False),
    ("nats://broker", "nats://broker:4222", 4222, False, False),
    ("tls://broker:7422", "tls://broker:7422", 7422, True, False),
    ("nats://s3cret@broker:1", "nats://broker:1", 1, False, True),
    ("nats://[::1]:4222", "nats://::1:4222", 4222, False, False),
])
def test_broker_urls(text, shown, port, tls, creds):
    url = parse_broker_url(text)
    assert (str(url), url.port, url.tls, url.has_credentials) == (shown, port, tls, creds)
    assert "s3cret" not in str(url) and "s3cret" not in repr(url.host)


@pytest.mark.parametrize("text", ["broker:4222", "http://broker:80", "nats://", "nats://host:0", "nats://host:99999",
                                  "ws://host:1", "nats://user:s3cret@host:x", "nats://host:1/path"])
def test_bad_broker_urls_say_so_without_their_credentials(text):
    with pytest.raises(ValueError) as info:
        parse_broker_url(text)
    assert "s3cret" not in str(info.value)


def test_credentials_map_onto_the_client_options():
    url = parse_broker_url("nats://broker:4222")
    plain = client_options(url, name="n")
    assert "token" not in plain and "tls" not in plain and plain["max_reconnect_attempts"] == -1
    ctx = ssl.create_default_context()
    both = client_options(url, name="n", token="t" * 20, tls=ctx)
    assert both["token"] == "t" * 20 and both["tls"] is ctx and both["tls_hostname"] == "broker"
    assert isinstance(client_options(parse_broker_url("tls://broker"), name="n")["tls"], ssl.SSLContext)


def test_which_connection_errors_no_retry_can_help():
    class Error(Exception):
        pass
    assert "token" in fatal_connect_error(Error("nats: 'Authorization Violation'"))
    cert = ssl.SSLCertVerificationError("x")
    cert.verify_message = "self-signed certificate"
    assert "--tls-ca" in fatal_connect_error(cert)
    assert fatal_connect_error(ConnectionRefusedError(111, "refused")) is None
    assert fatal_connect_error(TimeoutError()) is None
