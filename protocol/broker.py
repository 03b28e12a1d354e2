"""Sessions through a NATS broker: the subjects, the session ids and the messages both ends agree on.

No I/O (the clients are `analyzer.publisher` and `synthesizer.broker`).  A session through the
broker is the same bytes as over TCP, cut into messages::

    analyzer                                   broker                            synthesizer(s)
    request  ninebyte.announce.<id>  (the header)  --queue group--> one member: judges it, opens
    <- reply (the protocol's Accept / Reject bytes)                  its outputs, subscribes to:
    publish  ninebyte.session.<id>:  the header, then frame batches, then the end
    request  ninebyte.renderer.<id>  -> u32 frames received (the renderer is there; none: it is gone)
    answers  ninebyte.publisher.<id> <- (the analyzer is there; none: it is gone)

Why a claim on a queue subject rather than the frames on one: a queue group hands each *message*
to one member, so frames published to a queue subject would be spread over the renderers.  The
announcement is the one message a queue group shares out; the member that takes it subscribes,
alone and before it answers Accept, to the session's own subject, so it gets every frame, in the
order the analyzer published them (NATS keeps one publisher's order on a subject).  Any viewer may
subscribe to the same subject.

A session is one unbroken path: when the broker, the analyzer or the renderer goes away, that
session ends (its video closed), and the analyzer announces a fresh one with a fresh id and header
(as over TCP, where a reconnection is a new session).

Messages on ``ninebyte.session.<id>``, told apart by their first byte:

* the session header's bytes exactly (they begin with the header magic, ``9BYT``; never the token:
  through the broker the token is the broker's own credential);
* ``F`` + u32 little-endian index of the first frame + one or more consecutive frames' wire bytes;
* ``E`` + the reason the analyzer ended the session (utf-8): the end of the stream.

The concatenated frames of a session are its recording's frames; the index lets a receiver see
frames the broker dropped (a slow consumer) instead of silently numbering the rest wrong.
"""

from __future__ import annotations

import re
import secrets
import ssl
import string
import struct
import time
from dataclasses import dataclass

from .address import parse_host_port
from .errors import LocalProtocolError, RemoteProtocolError
from .header import HEADER_MAGIC, MAX_HEADER_SIZE

__all__ = [
    "QUEUE_GROUP", "LIVE_OPENED", "LIVE_CLOSED", "LIVE_LIST", "ANNOUNCE_WILDCARD", "DEFAULT_BROKER_PORT",
    "SessionSubjects", "new_session_id", "check_session_id", "session_id_of", "FramesMessage", "EndMessage",
    "HeaderMessage", "encode_frames", "encode_end", "parse_session_message", "encode_count", "decode_count",
    "BrokerUrl", "parse_broker_url", "MAX_FRAMES_PER_MESSAGE", "client_options", "fatal_connect_error",
]

PREFIX = "ninebyte"
QUEUE_GROUP = "ninebyte-renderers"  # the synthesizers that share the sessions
ANNOUNCE_WILDCARD = f"{PREFIX}.announce.*"
# For viewers: a renderer publishes each session it opens and closes, and answers LIVE_LIST
# (every renderer answers: the list is the union of their replies), JSON (`synthesizer.broker.live`).
LIVE_OPENED = f"{PREFIX}.live.opened"
LIVE_CLOSED = f"{PREFIX}.live.closed"
LIVE_LIST = f"{PREFIX}.live.list"
DEFAULT_BROKER_PORT = 4222
MAX_FRAMES_PER_MESSAGE = 4096  # a batch the analyzer sends after a stall; far under NATS's 1 MB payload

_HOST = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9._-]*$")
_IPV6 = re.compile(r"^[0-9A-Fa-f:.]+$")
_ID = re.compile(r"^[A-Za-z0-9_-]{1,96}$")  # a NATS subject token and a safe file name
_NAME = re.compile(r"[^A-Za-z0-9_-]+")
_ALPHABET = string.ascii_letters + string.digits
_INDEX = struct.Struct("<I")
_COUNT = struct.Struct("<I")
FRAMES_TAG = b"F"
END_TAG = b"E"


@dataclass(frozen=True)
class SessionSubjects:
    """The subjects of one session (``id`` checked by `check_session_id`)."""

    id: str

    def __post_init__(self) -> None:
        check_session_id(self.id)

    @property
    def announce(self) -> str:
        return f"{PREFIX}.announce.{self.id}"

    @property
    def session(self) -> str:
        return f"{PREFIX}.session.{self.id}"

    @property
    def renderer(self) -> str:
        return f"{PREFIX}.renderer.{self.id}"

    @property
    def publisher(self) -> str:
        return f"{PREFIX}.publisher.{self.id}"


def new_session_id(name: str | None, now: float | None = None) -> str:
    """A fresh id: date-time, the session name made safe (at most 40 characters), 8 random
    characters (two analyzers with one name in one second still differ)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    clean = _NAME.sub("_", name or "").strip("_-")[:40]
    tail = "".join(secrets.choice(_ALPHABET) for _ in range(8))
    return f"{stamp}-{clean}-{tail}" if clean else f"{stamp}-{tail}"


def check_session_id(session_id: object) -> str:
    """``session_id`` if it can name a session (letters, digits, ``_``, ``-``; 1..96), else
    `RemoteProtocolError` (it comes from a peer, inside a subject)."""
    if not isinstance(session_id, str) or not _ID.match(session_id):
        raise RemoteProtocolError(0, f"session id {str(session_id)[:100]!r} is not 1..96 letters, digits, '_' or '-'")
    return session_id


def session_id_of(subject: str) -> str:
    """The session id of one of its subjects, ``ninebyte.<kind>.<id>`` (checked)."""
    parts = subject.split(".")
    if len(parts) != 3 or parts[0] != PREFIX:
        raise RemoteProtocolError(0, f"subject {subject[:120]!r} is not ninebyte.<kind>.<session id>")
    return check_session_id(parts[2])


# ------------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class HeaderMessage:
    raw: bytes


@dataclass(frozen=True)
class FramesMessage:
    """``count`` consecutive frames from index ``first``; ``data`` is their wire bytes."""

    first: int
    data: bytes
    count: int


@dataclass(frozen=True)
class EndMessage:
    reason: str


def encode_frames(first: int, data: bytes) -> bytes:
    if not 0 <= first <= 0xFFFFFFFF:
        raise LocalProtocolError(f"frame index must fit in u32, got {first}")
    if not data:
        raise LocalProtocolError("a frames message carries at least one frame")
    return FRAMES_TAG + _INDEX.pack(first) + data


def encode_end(reason: str = "") -> bytes:
    return END_TAG + reason.encode("utf-8")[:1024]


def parse_session_message(payload: bytes, frame_bytes: int) -> HeaderMessage | FramesMessage | EndMessage:
    """One message of a session's subject; `RemoteProtocolError` for anything else (an empty
    message, an unknown tag, a batch that is not whole frames of ``frame_bytes``)."""
    payload = bytes(payload)
    tag = payload[:1]
    if payload.startswith(HEADER_MAGIC):
        if len(payload) > MAX_HEADER_SIZE:
            raise RemoteProtocolError(0, f"a {len(payload)}-byte header message (at most {MAX_HEADER_SIZE})")
        return HeaderMessage(payload)
    if tag == FRAMES_TAG:
        data = payload[1 + _INDEX.size:]
        if len(payload) < 1 + _INDEX.size or not data or len(data) % frame_bytes:
            raise RemoteProtocolError(0, f"a frames message of {len(data)} bytes is not whole {frame_bytes}-byte frames")
        count = len(data) // frame_bytes
        if count > MAX_FRAMES_PER_MESSAGE:
            raise RemoteProtocolError(0, f"{count} frames in one message (at most {MAX_FRAMES_PER_MESSAGE})")
        return FramesMessage(_INDEX.unpack_from(payload, 1)[0], data, count)
    if tag == END_TAG:
        return EndMessage(payload[1:].decode("utf-8", errors="replace"))
    raise RemoteProtocolError(0, f"not a session message (first byte {payload[:1]!r})")


def encode_count(n: int) -> bytes:
    """A renderer's answer to its liveness check: how many frames it has received."""
    return _COUNT.pack(min(max(n, 0), 0xFFFFFFFF))


def decode_count(payload: bytes) -> int | None:
    return _COUNT.unpack(payload)[0] if len(payload) == _COUNT.size else None


# ------------------------------------------------------------------------------- the broker's address


@dataclass(frozen=True)
class BrokerUrl:
    """``nats://HOST:PORT`` (``tls://`` asks for TLS); ``url`` is what the client is given
    (credentials in the URL are kept, but never shown: ``str`` leaves them out)."""

    url: str
    host: str
    port: int
    tls: bool
    has_credentials: bool

    def __str__(self) -> str:
        return f"{'tls' if self.tls else 'nats'}://{self.host}:{self.port}"


def parse_broker_url(text: str) -> BrokerUrl:
    """``nats://[USER[:PASS]@]HOST[:PORT]`` or ``tls://...`` (port 4222 unless given); ValueError
    naming the text (without its credentials) otherwise."""
    scheme, sep, rest = text.partition("://")
    credentials, at, hostport = rest.rpartition("@")
    shown = f"{scheme}://{hostport}" if sep else text.rpartition("@")[2]
    if not sep or scheme not in ("nats", "tls") or not hostport or "/" in hostport.rstrip("/"):
        raise ValueError(f"expected nats://HOST:PORT or tls://HOST:PORT, got {shown!r}")
    hostport = hostport.rstrip("/")
    if not re.search(r":\d+$", hostport):
        hostport = f"{hostport}:{DEFAULT_BROKER_PORT}"
    try:
        host, port = parse_host_port(hostport)
    except ValueError:
        raise ValueError(f"expected nats://HOST:PORT or tls://HOST:PORT, got {shown!r}") from None
    if not (_HOST.match(host) or (":" in host and _IPV6.match(host))):
        raise ValueError(f"expected nats://HOST:PORT or tls://HOST:PORT, got {shown!r}")
    netloc = f"[{host}]" if ":" in host else host
    return BrokerUrl(f"{scheme}://{credentials + at}{netloc}:{port}", host, port, scheme == "tls", bool(at))


def client_options(url: BrokerUrl, *, name: str, token: str | None = None, tls: ssl.SSLContext | None = None,
                   reconnect_wait_s: float = 1.0, connect_timeout_s: float = 2.0,
                   pending_bytes: int = 64 * 1024) -> dict:
    """nats-py's ``connect`` arguments for either end: issue 12's credentials mapped onto the
    broker's own (the token file's secret as NATS's token, the TLS context as its TLS); reconnect
    for ever (each end decides itself what a lost connection means for its sessions); pings every
    5 s, so a broker that vanished without closing the socket is noticed within about 15 s."""
    options = dict(servers=[url.url], name=name[:100], allow_reconnect=True, max_reconnect_attempts=-1,
                   reconnect_time_wait=reconnect_wait_s, connect_timeout=connect_timeout_s,
                   pending_size=pending_bytes, flush_timeout=5.0, ping_interval=5, max_outstanding_pings=2)
    if token is not None:
        options["token"] = token
    if tls is not None or url.tls:
        options["tls"] = tls if tls is not None else _default_tls()
        options["tls_hostname"] = url.host
    return options


def _default_tls() -> ssl.SSLContext:
    from .tls import client_context
    return client_context(None)


def fatal_connect_error(exc: BaseException) -> str | None:
    """Why no retry can help a connection that failed with ``exc`` (None: retry): refused
    credentials, an untrusted certificate, TLS wanted on one side only."""
    text = str(exc).lower()
    kind = type(exc).__name__
    if "authorization violation" in text or kind in ("AuthorizationError", "ErrAuthorization"):
        return ("the broker refused our credentials (Authorization Violation): give the broker's token with "
                "--token-file FILE")
    if isinstance(exc, ssl.SSLCertVerificationError):
        return (f"TLS: the broker's certificate is not trusted ({exc.verify_message}); give --tls-ca FILE with "
                "its certificate or CA")
    if kind in ("SecureConnRequiredError", "ErrSecureConnRequired") or "secure connection required" in text:
        return "the broker requires TLS: use a tls:// URL or --tls-ca FILE"
    if kind in ("SecureConnWantedError", "ErrSecureConnWanted"):
        return "TLS was asked for, but the broker does not offer it"
    return None
