"""Typed protocol errors that say whose fault a problem is.

No I/O here.  Two concrete kinds under one base, as in h11:

* `LocalProtocolError`: our own caller misused the API (encode a frame with five
  probabilities, a NaN angle, feed bytes after the end of the stream, ...).
* `RemoteProtocolError`: the peer (or a recording file) sent bytes that break the
  format.  It carries the byte ``offset`` in the stream where the problem starts
  and a short ``reason``, so one line says exactly what is wrong and where:
  ``offset 23: frame bytes sum to 254, expected 255``.
"""

from __future__ import annotations

__all__ = ["ProtocolError", "LocalProtocolError", "RemoteProtocolError"]


class ProtocolError(Exception):
    """Base of every ninebyte wire-format error; never raised itself."""

    def __init__(self, message: str) -> None:
        if type(self) is ProtocolError:
            raise TypeError("ProtocolError is abstract; raise LocalProtocolError or RemoteProtocolError")
        super().__init__(message)


class LocalProtocolError(ProtocolError):
    """Our caller asked for something the format cannot express or the API forbids."""


class RemoteProtocolError(ProtocolError):
    """The received bytes break the format.

    Attributes:
        offset: byte offset in the stream (or file) where the problem starts.
        reason: short text without the offset.
        kind: machine-readable tag: ``"bad_magic"`` when the stream does not begin
            with the expected magic (not a ninebyte peer at all), else ``"malformed"``.
            `protocol.reply.reject_for` maps it onto a reply code.
        source: optional name of where the bytes came from (a file path), put in
            front of the message.
    """

    def __init__(self, offset: int, reason: str, *, kind: str = "malformed", source: str | None = None) -> None:
        self.offset = offset
        self.reason = reason
        self.kind = kind
        self.source = source
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}offset {offset}: {reason}")

    def with_source(self, source: str) -> "RemoteProtocolError":
        """The same error, naming where the bytes came from (e.g. a recording's path)."""
        return RemoteProtocolError(self.offset, self.reason, kind=self.kind, source=source)

    def __eq__(self, other: object) -> bool:
        # Value equality lets tests compare the error of a byte-at-a-time run with
        # that of an all-at-once run.
        if not isinstance(other, RemoteProtocolError):
            return NotImplemented
        return (self.offset, self.reason, self.kind, self.source) == (
            other.offset, other.reason, other.kind, other.source)

    def __hash__(self) -> int:
        return hash((self.offset, self.reason, self.kind, self.source))

    def __reduce__(self):  # keep pickling (multiprocessing) working with keyword-only args
        return (_rebuild_remote, (self.offset, self.reason, self.kind, self.source))


def _rebuild_remote(offset: int, reason: str, kind: str, source: str | None) -> RemoteProtocolError:
    return RemoteProtocolError(offset, reason, kind=kind, source=source)
