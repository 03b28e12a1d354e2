"""synthesizer.broker.link: a broker session's messages read as the byte stream a TCP session gives."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from protocol.broker import encode_end, encode_frames
from protocol.decoder import FrameReceived, HeaderReceived, StreamEnded, iter_events
from protocol.errors import RemoteProtocolError
from protocol.frame import encode_frame
from protocol.header import SessionHeader
from synthesizer.broker.link import ReplyWriter, SubjectReader


def _frames(n: int, start: int = 0) -> list[bytes]:
    return [encode_frame(np.eye(6)[i % 6] + 0.1, yaw=i % 90, pitch=0, roll=0) for i in range(start, start + n)]


async def _alive() -> bool:
    return True


async def _gone() -> bool:
    return False


async def _read_all(reader: SubjectReader) -> list[bytes]:
    chunks = []
    while chunk := await reader.read(1 << 16):
        chunks.append(chunk)
    return chunks


def test_the_stream_is_the_header_then_the_frames_in_order(fingerprint):
    header = SessionHeader(30.0, fingerprint, session_name="s").encode()
    frames = _frames(10)
    reader = SubjectReader(header, 9, _alive)
    reader.deliver(header)  # the subject repeats the announced header: skipped
    reader.deliver(encode_frames(0, b"".join(frames[:4])))
    reader.deliver(encode_frames(4, b"".join(frames[4:])))
    reader.deliver(encode_end("done"))
    chunks = asyncio.run(_read_all(reader))
    events = list(iter_events(chunks))
    assert isinstance(events[0], HeaderReceived) and events[0].raw == header
    assert [e.raw for e in events if isinstance(e, FrameReceived)] == frames
    assert events[-1] == StreamEnded(0)
    assert (reader.received, reader.lost) == (10, 0)


def test_frames_missing_between_batches_are_counted_not_hidden(fingerprint):
    header = SessionHeader(30.0, fingerprint).encode()
    reader = SubjectReader(header, 9, _alive)
    reader.deliver(encode_frames(0, b"".join(_frames(2))))
    reader.deliver(encode_frames(5, b"".join(_frames(3, 5))))  # 2..4 never came
    reader.deliver(encode_frames(6, b"".join(_frames(4, 6))))  # 6, 7 again: passed over
    reader.deliver(encode_end())
    chunks = asyncio.run(_read_all(reader))
    assert len(b"".join(chunks[1:])) == 9 * (2 + 3 + 2)
    assert reader.lost == 3


def test_a_renderer_behind_keeps_the_newest_frames(fingerprint):
    header = SessionHeader(30.0, fingerprint).encode()
    reader = SubjectReader(header, 9, _alive, backlog_frames=8)
    for i in range(20):
        reader.deliver(encode_frames(i, _frames(1, i)[0]))
    reader.deliver(encode_end())
    chunks = asyncio.run(_read_all(reader))
    assert b"".join(chunks[1:]) == b"".join(_frames(8, 12))  # the oldest 12 went, as over a slow TCP link
    assert reader.lost == 12


def test_another_header_or_garbage_ends_the_session_as_malformed(fingerprint):
    header = SessionHeader(30.0, fingerprint, session_name="a").encode()
    for bad in (SessionHeader(30.0, fingerprint, session_name="b").encode(), b"Xgarbage", encode_frames(0, bytes(10))):
        reader = SubjectReader(header, 9, _alive)
        reader.deliver(bad)
        with pytest.raises(RemoteProtocolError):
            asyncio.run(_read_all(reader))


def test_an_analyzer_that_is_gone_ends_the_session_at_once(fingerprint):
    reader = SubjectReader(SessionHeader(30.0, fingerprint).encode(), 9, _gone, quiet_s=0.05)
    with pytest.raises(ConnectionResetError):
        asyncio.run(asyncio.wait_for(_read_all(reader), 5))


def test_one_still_there_is_waited_for(fingerprint):
    async def late():
        reader = SubjectReader(SessionHeader(30.0, fingerprint).encode(), 9, _alive, quiet_s=0.02)
        asyncio.get_running_loop().call_later(0.2, reader.deliver, encode_end())
        return await _read_all(reader)
    assert len(asyncio.run(late())) == 1  # the header, then (after several quiet checks) the end


def test_the_writer_answers_once_and_releases_once():
    answered, released = [], []

    async def respond(data):
        answered.append(data)

    async def go():
        writer = ReplyWriter(respond, ("broker", "nats://h:1"), on_close=lambda: released.append(1))
        writer.write(b"abc")
        await writer.drain()
        writer.write(b"more")
        await writer.drain()
        writer.close()
        writer.close()
        return writer
    writer = asyncio.run(go())
    assert answered == [b"abc"] and released == [1] and writer.get_extra_info("peername") == ("broker", "nats://h:1")
