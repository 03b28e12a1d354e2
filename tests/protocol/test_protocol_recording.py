"""Recordings: the file is the wire bytes; truncated tails and corrupt data are reported, not fatal."""

from __future__ import annotations

import pytest

from protocol.decoder import FrameReceived, HeaderReceived, StreamDecoder, StreamEnded, iter_events
from protocol.errors import LocalProtocolError, RemoteProtocolError
from protocol.frame import FRAME_SIZE, Frame, encode_frame
from protocol.header import SessionHeader
from protocol.recording import RECORDING_SUFFIX, RecordingWriter, iter_recording, read_recording

HEADER = SessionHeader(fps=25, model_fingerprint=b"\x11" * 32, session_name="rec", source="test")
FRAMES = [encode_frame([1 + i, 1, 1, 1, 1, 0], i, -i, 2 * i) for i in range(12)]


@pytest.fixture
def recording_path(tmp_path):
    path = tmp_path / f"session{RECORDING_SUFFIX}"
    with RecordingWriter(path, HEADER) as writer:
        for raw in FRAMES:
            writer.write_frame(raw)
    return path


def test_file_is_exactly_the_wire_bytes(recording_path):
    assert recording_path.read_bytes() == HEADER.encode() + b"".join(FRAMES)
    # Replaying is sending the file: a stream decoder reads it like a socket.
    events = list(iter_events([recording_path.read_bytes()], StreamDecoder()))
    assert events[0].header == HEADER and [e.raw for e in events[1:-1]] == FRAMES


def test_read_round_trip(recording_path):
    rec = read_recording(recording_path)
    assert rec.header == HEADER and rec.raw_header == HEADER.encode()
    assert rec.raw_frames == FRAMES
    assert [f.encode() for f in rec.frames] == FRAMES
    assert rec.truncated_bytes == 0 and rec.error is None
    assert len(rec) == 12 and rec.duration_s == pytest.approx(12 / 25)


def test_each_frame_reaches_the_os_before_close(tmp_path):
    path = tmp_path / "live.nb"
    writer = RecordingWriter(path, HEADER, fsync=False)
    writer.write_frame(FRAMES[0])
    writer.write_frame(Frame((0, 0, 0, 0, 0, 1), 1, 2, 3))
    # Another reader sees both frames while the writer is still open.
    assert read_recording(path).raw_frames == [FRAMES[0], encode_frame([0, 0, 0, 0, 0, 1], 1, 2, 3)]
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(LocalProtocolError):
        writer.write_frame(FRAMES[0])


@pytest.mark.parametrize("tail", [1, 4, FRAME_SIZE - 1])
def test_truncated_tail_keeps_every_whole_frame(recording_path, tail):
    data = recording_path.read_bytes()
    recording_path.write_bytes(data[:len(data) - FRAME_SIZE + tail])
    rec = read_recording(recording_path)
    assert rec.raw_frames == FRAMES[:-1]
    assert rec.truncated_bytes == tail and rec.error is None
    events = list(iter_recording(recording_path, chunk_size=7))
    assert events[-1] == StreamEnded(tail)
    assert sum(isinstance(e, FrameReceived) for e in events) == len(FRAMES) - 1


def test_corrupt_frame_mid_file(recording_path):
    data = bytearray(recording_path.read_bytes())
    offset = len(HEADER.encode()) + 5 * FRAME_SIZE + 7  # pitch byte of frame 5
    data[offset] = 0x80
    recording_path.write_bytes(bytes(data))
    with pytest.raises(RemoteProtocolError) as info:
        read_recording(recording_path)
    assert info.value.offset == offset
    assert str(info.value).startswith(f"{recording_path}: offset {offset}: pitch byte is 0x80")
    rec = read_recording(recording_path, on_error="stop")
    assert rec.raw_frames == FRAMES[:5] and rec.error == info.value
    assert rec.header == HEADER


def test_streaming_reader_yields_up_to_the_damage(recording_path):
    data = bytearray(recording_path.read_bytes())
    data[len(HEADER.encode()) + 3 * FRAME_SIZE] ^= 0xFF
    recording_path.write_bytes(bytes(data))
    seen = []
    with pytest.raises(RemoteProtocolError):
        for event in iter_recording(recording_path, chunk_size=5):
            seen.append(event)
    assert isinstance(seen[0], HeaderReceived) and [e.index for e in seen[1:]] == [0, 1, 2]


@pytest.mark.parametrize("content, words", [
    (b"", "is empty"),
    (HEADER.encode()[:20], "ends after 20 bytes"),
    (b"RIFF....WAVEfmt ", "bad magic"),
])
def test_files_without_a_header(tmp_path, content, words):
    path = tmp_path / "bad.nb"
    path.write_bytes(content)
    with pytest.raises(RemoteProtocolError, match=words):
        read_recording(path)
    rec = read_recording(path, on_error="stop")
    assert rec.header is None and rec.frames == [] and words in str(rec.error)


def test_writer_refuses_to_lose_or_corrupt_data(recording_path, tmp_path):
    before = recording_path.read_bytes()
    with pytest.raises(FileExistsError):
        RecordingWriter(recording_path, HEADER)
    assert recording_path.read_bytes() == before
    with RecordingWriter(tmp_path / "w.nb", HEADER.encode()) as writer:
        with pytest.raises(LocalProtocolError):
            writer.write_frame(b"\x01" * 9)  # sums to 6
        with pytest.raises(LocalProtocolError):
            writer.write_frame(FRAMES[0][:8])
        assert writer.frames_written == 0
    with pytest.raises(LocalProtocolError):
        RecordingWriter(tmp_path / "h.nb", b"not a header")
    with RecordingWriter(recording_path, HEADER, overwrite=True) as writer:
        writer.write_frame(FRAMES[3])
    assert read_recording(recording_path).raw_frames == [FRAMES[3]]


def test_on_error_is_checked(recording_path):
    with pytest.raises(LocalProtocolError):
        read_recording(recording_path, on_error="ignore")
