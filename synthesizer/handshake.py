"""The session handshake: read the header (with a deadline), judge it, answer it.

`judge_header` is the one place a header is checked before a session is accepted: its
credentials first (the token, when the server requires one: a stranger learns nothing else),
then the protocol checks (magic, version, model fingerprint), then the server's own policy
(its session limit).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from protocol.credentials import auth_failure
from protocol.decoder import HeaderReceived, StreamDecoder, StreamEnded
from protocol.errors import RemoteProtocolError
from protocol.header import SessionHeader
from protocol.reply import Reject, RejectCode, Reply, check_header, reject_for

log = logging.getLogger(__name__)


class HandshakeFailed(Exception):
    """The peer never sent a usable header; ``reply`` (if any) is what to answer before closing."""

    def __init__(self, message: str, reply: Reject | None = None, level: int = logging.INFO):
        super().__init__(message)
        self.reply, self.level = reply, level


async def read_header(reader: asyncio.StreamReader, decoder: StreamDecoder, read_size: int,
                      timeout: float) -> SessionHeader:
    """The session header, within ``timeout`` seconds; `HandshakeFailed` otherwise."""
    try:
        return await asyncio.wait_for(_next_header(reader, decoder, read_size), timeout)
    except RemoteProtocolError as exc:
        raise HandshakeFailed(f"bad header, rejected: {exc}", reject_for(exc), logging.WARNING) from None
    except (TimeoutError, asyncio.TimeoutError):
        raise HandshakeFailed(f"no session header within {timeout:.1f} s; closing", None, logging.WARNING) from None
    except ConnectionError as exc:
        raise HandshakeFailed(f"connection lost during the handshake: {exc}") from None


async def _next_header(reader: asyncio.StreamReader, decoder: StreamDecoder, read_size: int) -> SessionHeader:
    while True:
        event = decoder.next_event()
        if isinstance(event, HeaderReceived):
            return event.header
        if isinstance(event, StreamEnded):
            raise HandshakeFailed(f"peer closed before a complete header ({event.truncated_bytes} bytes)")
        decoder.receive_data(await reader.read(read_size))


BUSY_REASON = "the synthesizer is at its session limit; try again later"


def judge_header(header: SessionHeader, fingerprint: bytes, reserve: Callable[[], bool],
                 token: str | None = None) -> Reply:
    """Accept, or the Reject to answer: the token first (``token`` None: none required), then the
    protocol's verdict, then the session limit (``reserve()`` takes a session slot if one is free;
    only a header that passed asks)."""
    if (why := auth_failure(token, header.token)) is not None:
        return Reject(RejectCode.AUTH, why)
    reply = check_header(header, fingerprint)
    if isinstance(reply, Reject):
        return reply
    if not reserve():
        return Reject(RejectCode.BUSY, BUSY_REASON)
    return reply


def outputs_unavailable(error: Exception) -> Reject:
    return Reject.truncating(RejectCode.OUTPUT_UNAVAILABLE, f"the synthesizer cannot open its outputs: {error}")


async def answer(writer: asyncio.StreamWriter, reply: Reply) -> None:
    writer.write(reply.encode())
    await writer.drain()


def describe(reject: Reject) -> str:
    code = reject.code.name if isinstance(reject.code, RejectCode) else str(reject.code)
    return f"({code}): {reject.reason}"
