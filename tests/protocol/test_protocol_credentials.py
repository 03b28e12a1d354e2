"""Tokens: reading the file, constant-time matching, the TOKEN header field, and recordings without it."""

from __future__ import annotations

import logging
import struct

import pytest

from protocol.credentials import (
    MAX_TOKEN_BYTES, MIN_TOKEN_CHARS, CredentialsError, auth_failure, load_token, token_matches,
)
from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.frame import encode_frame
from protocol.header import FieldType, SessionHeader
from protocol.recording import RecordingWriter, read_recording

FP = bytes(range(32))
TOKEN = "s3cr3t-Token_0123456789"


def _token_file(tmp_path, content: bytes, mode: int = 0o600):
    path = tmp_path / "token"
    path.write_bytes(content)
    path.chmod(mode)
    return path


def test_load_token_drops_the_final_newline(tmp_path):
    assert load_token(_token_file(tmp_path, TOKEN.encode() + b"\n")) == TOKEN


@pytest.mark.parametrize("content, words", [
    (b"", "empty"),
    (b"  \n", "empty"),
    (b"short", f"at least {MIN_TOKEN_CHARS}"),
    ("jeton-secret-très-long".encode(), "printable ASCII"),
    (b"two words in one token", "printable ASCII"),
    (b"x" * (MAX_TOKEN_BYTES + 1), f"1..{MAX_TOKEN_BYTES}"),
])
def test_unusable_token_files_are_one_line_that_never_quotes_the_token(tmp_path, content, words):
    with pytest.raises(CredentialsError) as info:
        load_token(_token_file(tmp_path, content))
    message = str(info.value)
    assert words in message and "\n" not in message and str(tmp_path / "token") in message
    if content.strip():
        assert content.strip().decode("utf-8") not in message


def test_missing_token_file(tmp_path):
    with pytest.raises(CredentialsError, match="No such file"):
        load_token(tmp_path / "absent")


def test_a_token_file_others_can_read_is_a_warning(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="protocol.credentials"):
        assert load_token(_token_file(tmp_path, TOKEN.encode(), mode=0o644)) == TOKEN
    assert "chmod 600" in caplog.text and TOKEN not in caplog.text


def test_token_matching():
    assert token_matches(TOKEN, TOKEN)
    assert not token_matches(TOKEN, TOKEN[:-1] + "X")
    assert not token_matches(TOKEN, TOKEN + "X")
    assert not token_matches(TOKEN, None)
    assert auth_failure(None, None) is None and auth_failure(None, "anything") is None
    assert auth_failure(TOKEN, TOKEN) is None
    assert "--token-file" in auth_failure(TOKEN, None)
    assert "does not match" in auth_failure(TOKEN, "wrong-token-0123456789")
    assert TOKEN not in auth_failure(TOKEN, "wrong-token-0123456789")


def test_token_field_on_the_wire_and_out_of_repr():
    header = SessionHeader(fps=30, model_fingerprint=FP, session_name="demo", token=TOKEN)
    raw = header.encode()
    assert raw.endswith(bytes([FieldType.TOKEN]) + struct.pack("<H", len(TOKEN)) + TOKEN.encode())
    assert SessionHeader.decode(raw) == header and SessionHeader.decode(raw).token == TOKEN
    assert TOKEN not in repr(header)
    assert header.without_token() == SessionHeader(fps=30, model_fingerprint=FP, session_name="demo")


@pytest.mark.parametrize("token", ["", "with space", "ünïcode", "x" * (MAX_TOKEN_BYTES + 1), b"bytes"])
def test_a_token_the_wire_cannot_carry_is_a_local_error_without_the_token(token):
    with pytest.raises(LocalProtocolError) as info:
        SessionHeader(fps=30, model_fingerprint=FP, token=token)
    assert not (isinstance(token, str) and len(token) > 1 and token in str(info.value))


def test_a_received_token_that_is_not_printable_ascii_is_malformed():
    value = "tok en".encode()
    block = bytes([FieldType.TOKEN]) + struct.pack("<H", len(value)) + value
    raw = b"9BYT\x01\x00" + struct.pack("<H", 3000) + FP + struct.pack("<H", len(block)) + block
    with pytest.raises(RemoteProtocolError, match="printable ASCII"):
        SessionHeader.decode(raw)


@pytest.mark.parametrize("as_bytes", [False, True])
def test_a_recording_never_holds_the_token(tmp_path, as_bytes):
    header = SessionHeader(fps=25, model_fingerprint=FP, session_name="shared", extra_fields=((99, b"x"),),
                           token=TOKEN)
    path = tmp_path / "session.nb"
    with RecordingWriter(path, header.encode() if as_bytes else header) as writer:
        writer.write_frame(encode_frame([1, 2, 3, 4, 5, 6], 0, 0, 0))
    data = path.read_bytes()
    assert TOKEN.encode() not in data
    recording = read_recording(path)
    assert recording.header == header.without_token() and len(recording.frames) == 1


def test_a_recording_keeps_header_bytes_without_a_token_exactly(tmp_path):
    # An unknown field before a known one: re-encoding would reorder them, so the bytes must be kept as given.
    block = bytes([99]) + struct.pack("<H", 1) + b"x" + bytes([1]) + struct.pack("<H", 2) + b"hi"
    raw = b"9BYT\x01\x00" + struct.pack("<H", 3000) + FP + struct.pack("<H", len(block)) + block
    path = tmp_path / "kept.nb"
    RecordingWriter(path, raw).close()
    assert path.read_bytes() == raw
