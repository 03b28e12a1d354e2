"""The TCP client that streams a session to a synthesizer, in its own thread.

The capture loop only calls `StreamClient.submit(frame_bytes, captured)`, which never
blocks: frames go into a bounded deque that drops the *oldest* frame when the network is
slower than the video (drops are counted).  The thread owns the socket:

    connect -> send the session header -> wait for the reply (protocol.decoder.ReplyDecoder)
      Accept  -> stream frames until the peer goes away -> reconnect
      Reject  -> log the reason; BUSY and OUTPUT_UNAVAILABLE are retried (the server's state,
                 which changes), anything else (model mismatch, version, malformed, the
                 token) is fatal for this client: it stops streaming, the analyzer keeps
                 analysing and recording.
    peer absent / gone -> retry with exponential backoff (capped), then a fresh header.

Each attempt ends in an `Outcome`, and the retry policy reads only that.  After `close`,
`failure()` says why the session was not streamed (refused for good, or nothing streamed
at all), which the CLI turns into its exit status.

Frames produced while no synthesizer listens are not replayed on reconnect: a session
resumes live, with a fresh header (they are counted as ``dropped_offline``).
"""

from __future__ import annotations

import collections
import enum
import logging
import select
import socket
import ssl
import threading
import time
from dataclasses import dataclass, field

from protocol.decoder import NEED_DATA, ReplyDecoder, StreamEnded
from protocol.errors import ProtocolError
from protocol.reply import REPLY_TIMEOUT_S, Accept, Reject, RejectCode

log = logging.getLogger(__name__)

# Refusals of the server's present state, not of this header: a full server has room later, and
# outputs it cannot open (a full disk, a folder not writable, a render worker too slow to open
# them) are its operator's to fix while the analyzer goes on: retried with backoff, and a session
# that never streamed still ends with exit status 5 and the last reason.  The other codes say that
# no retry of this header can succeed.
RETRYABLE_REJECTS = frozenset({RejectCode.BUSY, RejectCode.OUTPUT_UNAVAILABLE})
QUEUE_SIZE = 64  # frames held while the network is behind; the oldest go first
BACKOFF_MAX_S = 5.0  # the longest wait between reconnection attempts


class Outcome(enum.Enum):
    """How one connection attempt ended; `Backoff.after` decides the next step from it alone."""

    UNREACHABLE = "unreachable"  # no connection (refused, timed out, no route)
    LOST = "lost"  # connected, then failed before or without an Accept (closed, error, timeout)
    BUSY = "busy"  # a Reject worth retrying (`RETRYABLE_REJECTS`: the server is full, or its outputs unavailable)
    REFUSED = "refused"  # a Reject that no retry of this header can change: streaming stops for good
    ENDED = "ended"  # accepted and streamed, then the peer went away: it was there, retry soon
    CLOSED = "closed"  # we closed it (drained at the end of the run)

    @property
    def retry(self) -> bool:
        return self not in (Outcome.REFUSED, Outcome.CLOSED)

    @property
    def backoff_resets(self) -> bool:
        return self is Outcome.ENDED


@dataclass
class ClientStats:
    sent: int = 0
    dropped: int = 0  # oldest frames thrown away because the network was behind
    dropped_offline: int = 0  # frames made while no synthesizer accepted us
    connections: int = 0  # sessions accepted
    attempts: int = 0
    rejects: list[str] = field(default_factory=list)
    latencies_ms: list[float] = field(default_factory=list)  # capture -> bytes handed to the kernel

    def record_sent(self, batch: list[tuple[bytes, float]]) -> None:
        """Count (frame, captured) pairs just handed to the network, and their latency since capture."""
        now = time.perf_counter()
        self.sent += len(batch)
        self.latencies_ms.extend((now - c) * 1000.0 for _, c in batch)


def queue_frame(queue: collections.deque, stats: ClientStats, streaming: bool, frame: bytes,
                captured: float | None) -> bool:
    """The capture side of both wire sinks (this module's `StreamClient`, `analyzer.publisher`), under
    the caller's lock: while no session is accepted the frame is dropped (``dropped_offline``); a full
    queue loses its oldest frame (``dropped``).  True when the frame was queued."""
    if not streaming:
        stats.dropped_offline += 1
        return False
    if len(queue) == queue.maxlen:
        stats.dropped += 1
    queue.append((frame, time.perf_counter() if captured is None else captured))
    return True


def judge_reject(reply: Reject, stats: ClientStats, logger: logging.Logger | logging.LoggerAdapter) -> str | None:
    """Count a synthesizer's Reject: None when another try may be accepted (`RETRYABLE_REJECTS`,
    logged), else why streaming stops for good."""
    reason = f"{getattr(reply.code, 'name', reply.code)}: {reply.reason}"
    stats.rejects.append(reason)
    if reply.code in RETRYABLE_REJECTS:
        logger.warning("synthesizer cannot take the session now (%s); will retry", reason)
        return None
    return f"synthesizer rejected the session: {reason}"


class Backoff:
    """The reconnection policy of both wire sinks, read from each attempt's `Outcome` alone:
    exponential from ``initial_s`` up to ``max_s``, back to the start once a session was streamed."""

    def __init__(self, initial_s: float, max_s: float):
        self.initial_s, self.max_s = initial_s, max_s
        self._next_s = initial_s

    def after(self, outcome: Outcome) -> float | None:
        """Seconds to wait before the next attempt (0: at once); None: no next attempt."""
        if not outcome.retry:
            return None
        if outcome.backoff_resets:
            self._next_s = self.initial_s  # it was there: retry soon
            return 0.0
        delay, self._next_s = self._next_s, min(self._next_s * 2, self.max_s)
        return delay


class StreamClient:
    """Streams one analyzer session to ``host:port``; `start`, `submit` per frame, `close`."""

    def __init__(self, host: str, port: int, header: bytes, *, queue_size: int = QUEUE_SIZE,
                 backoff_initial_s: float = 0.1, backoff_max_s: float = BACKOFF_MAX_S,
                 connect_timeout_s: float = 2.0, reply_timeout_s: float = REPLY_TIMEOUT_S,
                 tls: ssl.SSLContext | None = None):
        self.host, self.port = host, port
        self.tls = tls  # protocol.tls.client_context(...) for a TLS listener, else plain TCP
        self.header = header
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.connect_timeout_s = connect_timeout_s
        self.reply_timeout_s = reply_timeout_s
        self.stats = ClientStats()
        self.fatal: str | None = None  # why streaming stopped for good
        self.streaming = threading.Event()  # set while a session is accepted
        self._settled = threading.Event()  # set once accepted, or refused for good
        self._queue: collections.deque = collections.deque(maxlen=queue_size)
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._drain = False
        self._thread = threading.Thread(target=self._run, name="stream-client", daemon=True)
        self._log = logging.LoggerAdapter(log, {"peer": f"{host}:{port}"})

    # ---- capture side -----------------------------------------------------------------
    def start(self) -> "StreamClient":
        self._thread.start()
        return self

    def wait_streaming(self, timeout_s: float) -> bool:
        """Wait until a session is accepted (True), refused for good or timed out (False)."""
        self._settled.wait(timeout_s)
        return self.streaming.is_set()

    def submit(self, frame: bytes, captured: float | None = None) -> None:
        """Queue one 9-byte frame; never blocks (drops the oldest when full)."""
        if self.fatal is not None:
            return
        with self._cond:
            if queue_frame(self._queue, self.stats, self.streaming.is_set(), frame, captured):
                self._cond.notify()

    def close(self, drain_timeout_s: float = 2.0) -> None:
        """Send what is queued (up to the timeout), then disconnect and stop the thread."""
        with self._cond:
            self._drain = True
            self._cond.notify()
        deadline = time.monotonic() + drain_timeout_s
        while self._queue and self.streaming.is_set() and time.monotonic() < deadline:
            time.sleep(0.005)
        self._stop.set()
        with self._cond:
            self._cond.notify()
        self._thread.join(timeout=drain_timeout_s + 1.0)

    def failure(self) -> str | None:
        """Why the session was not streamed, once closed: a refusal for good, or nothing
        streamed at all (every answer BUSY, or no synthesizer reached); None when it was."""
        if self.fatal is not None:
            return self.fatal
        if self.stats.connections:
            return None
        peer = f"{self.host}:{self.port}"
        if self.stats.rejects:
            return f"nothing was streamed: the synthesizer at {peer} answered {self.stats.rejects[-1]}"
        return f"nothing was streamed: no synthesizer accepted a connection at {peer}"

    # ---- network thread ---------------------------------------------------------------
    def _run(self) -> None:
        backoff = Backoff(self.backoff_initial_s, self.backoff_max_s)
        while not self._stop.is_set():
            delay = backoff.after(self._attempt())
            if delay is None or (delay and self._stop.wait(delay)):
                return

    def _attempt(self) -> Outcome:
        """One connection: connect, handshake, stream; how it ended."""
        self.stats.attempts += 1
        try:
            sock = self._connect()
        except ssl.SSLCertVerificationError as exc:  # no retry makes an untrusted certificate trusted
            return self._refused(f"TLS: the synthesizer's certificate is not trusted ({exc.verify_message}); "
                                 "give --tls-ca FILE with its certificate or CA")
        except ssl.SSLError as exc:
            self._log.warning("TLS handshake with %s:%d failed: %s", self.host, self.port, exc.reason or exc)
            return Outcome.UNREACHABLE
        except OSError as exc:
            self._log.debug("connect failed: %s", exc)
            return Outcome.UNREACHABLE
        try:
            return self._session(sock)
        except (OSError, ProtocolError) as exc:
            self._log.warning("synthesizer connection lost: %s", exc)
            return Outcome.LOST
        finally:
            self.streaming.clear()
            sock.close()

    def _connect(self) -> socket.socket:
        """The one place a socket to the synthesizer is made (TLS-wrapped, handshake done, when asked)."""
        sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self.tls is None:
            return sock
        try:
            return self.tls.wrap_socket(sock, server_hostname=self.host)
        except BaseException:
            sock.close()
            raise

    def _session(self, sock: socket.socket) -> Outcome:
        """Send the header, read the reply; stream on an Accept."""
        sock.settimeout(self.reply_timeout_s)
        sock.sendall(self.header)
        reply = self._read_reply(sock)
        if reply is None:
            self._log.warning("synthesizer closed the connection before replying")
            return Outcome.LOST
        if isinstance(reply, Reject):
            return self._rejected(reply)
        self.stats.connections += 1
        self._log.info("session accepted by %s:%d", self.host, self.port)
        with self._cond:
            self._queue.clear()  # nothing stale: the session starts live
        self.streaming.set()
        self._settled.set()
        sock.settimeout(None)
        return self._stream(sock)

    def _rejected(self, reply: Reject) -> Outcome:
        why = judge_reject(reply, self.stats, self._log)
        return Outcome.BUSY if why is None else self._refused(why)

    def _refused(self, why: str) -> Outcome:
        """Streaming stops for good (analysis and recording go on)."""
        self.fatal = why
        self._log.error("%s; streaming stops (analysis and recording go on)", self.fatal)
        self._settled.set()
        return Outcome.REFUSED

    def _stream(self, sock: socket.socket) -> Outcome:
        """Send queued frames in batches until we close or the peer goes away."""
        while not self._stop.is_set():
            with self._cond:
                while not self._queue and not self._stop.is_set() and not self._drain:
                    self._cond.wait(timeout=0.2)
                    if not self._queue and _peer_closed(sock):
                        return Outcome.ENDED
                batch = list(self._queue)
                self._queue.clear()
            if not batch:
                if self._drain:
                    return Outcome.CLOSED
                continue
            sock.sendall(b"".join(f for f, _ in batch))
            self.stats.record_sent(batch)
        return Outcome.CLOSED

    def _read_reply(self, sock: socket.socket) -> Accept | Reject | None:
        decoder = ReplyDecoder()
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            event = decoder.next_event()
            if isinstance(event, (Accept, Reject)):
                return event
            if isinstance(event, StreamEnded):
                return None
            assert event is NEED_DATA
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError("no reply from the synthesizer")
            sock.settimeout(remaining)
            decoder.receive_data(sock.recv(4096))


def _peer_closed(sock: socket.socket) -> bool:
    """True if the peer has closed (or sent anything: version 1 sends nothing after the reply)."""
    readable, _, _ = select.select([sock], [], [], 0)
    if not readable:
        return False
    try:
        data = sock.recv(1, socket.MSG_PEEK)
    except OSError:
        return True
    if data:
        log.warning("synthesizer sent unexpected bytes after its reply; reconnecting")
    return True
