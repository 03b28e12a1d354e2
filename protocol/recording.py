"""Recordings: the file adapter around the wire format.

Its I/O is files only (the package's I/O is listed in `protocol`'s docstring).  A recording is
exactly the bytes the analyzer sends on the wire — the session header, then one
frame per video frame (9 bytes, or 9 + k with the residual layer the header names) — so
replaying a recording is sending the file, and anything that reads a stream reads a
recording.  Suggested extension: `.nb`.  One exception: the header's TOKEN field (the
session's shared secret) is never written, since a recording gets shared and a credential
must not be.

Writing flushes every frame to the operating system as it is written (the file
is unbuffered), so a crash loses at most the frame being written; `close`
optionally fsyncs.  Reading tolerates that crash: a file cut inside a frame
yields every whole frame and reports the cut (``truncated_bytes``) instead of
failing.  Bytes that break the format mid-file raise `RemoteProtocolError`
naming the path and offset — or, with ``on_error="stop"``, come back as
``Recording.error`` alongside every frame before them.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .decoder import FrameReceived, HeaderReceived, StreamDecoder, StreamEnded, iter_events
from .errors import LocalProtocolError, RemoteProtocolError
from .frame import Frame, decode_frame
from .header import SessionHeader

__all__ = ["RECORDING_SUFFIX", "RecordingWriter", "Recording", "read_recording", "iter_recording"]

log = logging.getLogger(__name__)

RECORDING_SUFFIX = ".nb"
_CHUNK = 1 << 16


def _shareable_header(header: SessionHeader | bytes) -> tuple[SessionHeader, bytes]:
    """The header a recording holds, and its bytes: the given bytes exactly, unless they carry
    a token, which is dropped (the header is then re-encoded)."""
    if isinstance(header, SessionHeader):
        kept = header.without_token()
        return kept, kept.encode()
    raw = bytes(header)
    try:
        parsed = SessionHeader.decode(raw)
    except RemoteProtocolError as exc:
        raise LocalProtocolError(f"not a valid session header: {exc}") from None
    if parsed.token is None:
        return parsed, raw
    kept = parsed.without_token()
    return kept, kept.encode()


class RecordingWriter:
    """Writes a recording: the header at once, then each frame as it comes.

    ``RecordingWriter(path, header)`` refuses to replace an existing file unless
    ``overwrite=True`` (a recording is not lost by accident).  A header carrying a
    token is written without it.  Use as a context manager or call `close`.
    """

    def __init__(self, path: str | os.PathLike, header: SessionHeader | bytes, *,
                 overwrite: bool = False, fsync: bool = True) -> None:
        self.header, raw_header = _shareable_header(header)
        self.path = Path(path)
        self.fsync = fsync
        self.frames_written = 0
        # Unbuffered: every write goes straight to the OS, so each frame is flushed.
        self._file = open(self.path, "wb" if overwrite else "xb", buffering=0)
        try:
            self._write(raw_header)
        except BaseException:
            self._file.close()
            raise
        self.bytes_written = len(raw_header)

    def write_frame(self, frame: bytes | bytearray | memoryview | Frame) -> None:
        """Append one frame: its wire bytes (checked against the header's layout) or a `Frame` (encoded)."""
        if self._file.closed:
            raise LocalProtocolError(f"{self.path}: recording already closed")
        raw = frame.encode() if isinstance(frame, Frame) else bytes(frame)
        size = self.header.frame_bytes
        if len(raw) != size:
            raise LocalProtocolError(f"a frame of this session is {size} bytes, got {len(raw)}")
        if not isinstance(frame, Frame):
            try:
                decode_frame(raw, residual=self.header.residual)
            except RemoteProtocolError as exc:
                raise LocalProtocolError(f"not a valid frame: {exc.reason}") from None
        self._write(raw)
        self.frames_written += 1
        self.bytes_written += len(raw)

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:  # a raw write may be short
            written = self._file.write(view)
            view = view[written:]

    def close(self) -> None:
        """Finish the file (fsync first if asked); calling it again does nothing."""
        if self._file.closed:
            return
        try:
            if self.fsync:
                os.fsync(self._file.fileno())
        finally:
            self._file.close()
        log.debug("closed %s: %d frames, %d bytes", self.path, self.frames_written, self.bytes_written)

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


@dataclass
class Recording:
    """Everything readable from a recording file.

    header is None only when the file holds no complete header (then ``error``
    says why).  ``truncated_bytes`` counts an incomplete header or frame at the
    end; ``error`` is set (with ``on_error="stop"``) when bad bytes stopped the
    reading — the frames before them are all here.
    """

    header: SessionHeader | None
    frames: list[Frame] = field(default_factory=list)
    raw_frames: list[bytes] = field(default_factory=list)
    truncated_bytes: int = 0
    error: RemoteProtocolError | None = None
    raw_header: bytes = b""

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def duration_s(self) -> float:
        """Length in seconds at the header's frame rate (0 without a header)."""
        return len(self.frames) / self.header.fps if self.header else 0.0


def _chunks(path: Path, chunk_size: int) -> Iterator[bytes]:
    with open(path, "rb") as f:
        while chunk := f.read(chunk_size):
            yield chunk


def iter_recording(path: str | os.PathLike, chunk_size: int = _CHUNK) -> Iterator[HeaderReceived | FrameReceived | StreamEnded]:
    """The stream events of a recording file, read in chunks (constant memory).

    Ends with `StreamEnded`; raises `RemoteProtocolError` naming the path and
    offset at the first bad byte, after yielding everything before it.
    """
    path = Path(path)
    try:
        yield from iter_events(_chunks(path, chunk_size), StreamDecoder(max_buffer=max(chunk_size, _CHUNK) * 2))
    except RemoteProtocolError as exc:
        raise exc.with_source(str(path)) from None


def read_recording(path: str | os.PathLike, on_error: str = "raise") -> Recording:
    """Read a whole recording.

    ``on_error="raise"`` (default) raises `RemoteProtocolError` on bad bytes or a
    file without a complete header; ``on_error="stop"`` returns what was valid with
    the error in ``Recording.error``.  A truncated final frame is never an error.
    """
    if on_error not in ("raise", "stop"):
        raise LocalProtocolError(f"on_error must be 'raise' or 'stop', got {on_error!r}")
    path = Path(path)
    recording = Recording(header=None)
    try:
        for event in iter_recording(path):
            if isinstance(event, HeaderReceived):
                recording.header, recording.raw_header = event.header, event.raw
            elif isinstance(event, FrameReceived):
                recording.frames.append(event.frame)
                recording.raw_frames.append(event.raw)
            elif isinstance(event, StreamEnded):
                recording.truncated_bytes = event.truncated_bytes
        if recording.header is None:
            where = recording.truncated_bytes
            what = "is empty" if where == 0 else f"ends after {where} bytes, inside the session header"
            raise RemoteProtocolError(where, f"no session header: the file {what}", source=str(path))
    except RemoteProtocolError as exc:
        if on_error == "raise":
            raise
        recording.error = exc
    if recording.truncated_bytes and recording.header is not None:
        log.warning("%s: ignoring %d trailing bytes (an incomplete frame)", path, recording.truncated_bytes)
    return recording
