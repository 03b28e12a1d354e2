"""The analyzer's session through a NATS broker (``--publish nats://HOST:PORT``), in its own thread.

A wire sink with `analyzer.client.StreamClient`'s surface (``submit``, ``close``, ``stats``,
``fatal``, ``failure``, ``wait_streaming``), so the daemon treats both alike.  The subjects and
messages are `protocol.broker`'s; nats-py (on an asyncio loop in this thread) owns the connection,
its reconnections and its write buffer.  One session, step by step::

    connect (retried every ``reconnect_wait_s`` until the broker is there)
    -> request ninebyte.announce.<fresh id> with the header: one synthesizer of the queue group answers
         Accept  -> publish the header, then frame batches, on ninebyte.session.<id>; every
                    ``check_every_s`` ask ninebyte.renderer.<id> whether the renderer is still there
         Reject  -> BUSY and OUTPUT_UNAVAILABLE are retried (`analyzer.client.RETRYABLE_REJECTS`);
                    anything else is fatal for streaming (analysis goes on)
         no responders / no answer -> retried with backoff
    -> the renderer gone, or the broker connection lost: the session is over; a fresh one is
       announced (new id, same header) once the broker is there again.

What is dropped, and when (all counted in `ClientStats`):
* while no session is accepted (no broker, no synthesizer, between sessions): every frame, as
  ``dropped_offline`` — they are in the recording and the CSV, never replayed late;
* while streaming, when this thread falls behind the capture loop: the oldest of the
  ``queue_size`` queued frames (``dropped``);
* nats-py's own buffer (what is written but not yet on the socket) is capped at ``pending_bytes``;
  frames are never handed to it while it is disconnected, so it only ever holds what was written in
  the instant before a lost connection was noticed: a session that is over, which nobody receives.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import ssl
import threading

from analyzer.client import BACKOFF_MAX_S, QUEUE_SIZE, Backoff, ClientStats, Outcome, judge_reject, queue_frame
from protocol.broker import (MAX_FRAMES_PER_MESSAGE, BrokerUrl, SessionSubjects, decode_count, encode_end,
                             encode_frames, new_session_id)
from protocol.errors import ProtocolError
from protocol.header import SessionHeader
from protocol.reply import REPLY_TIMEOUT_S, Reject, decode_reply

log = logging.getLogger(__name__)

PENDING_BYTES = 64 * 1024  # nats-py's write buffer: ~1,000 nine-byte frame messages
CHECK_EVERY_S = 1.0  # how often the renderer is asked whether it is still there
MISSED_CHECKS = 5  # unanswered checks (2 s each) before a renderer counts as gone: a stuck one, not a
# closed or killed one (its subscription is gone, and the broker says "no responders" at once)


class BrokerPublisher:
    """Publishes one analyzer session through the broker at ``url``; `start`, `submit` per frame, `close`."""

    def __init__(self, url: BrokerUrl, header: SessionHeader, *, token: str | None = None,
                 tls: ssl.SSLContext | None = None, queue_size: int = QUEUE_SIZE,
                 backoff_initial_s: float = 0.1, backoff_max_s: float = BACKOFF_MAX_S,
                 reconnect_wait_s: float = 1.0, connect_timeout_s: float = 2.0,
                 reply_timeout_s: float = REPLY_TIMEOUT_S,
                 check_every_s: float = CHECK_EVERY_S, pending_bytes: int = PENDING_BYTES):
        self.url, self.token, self.tls = url, token, tls
        self.header = header.without_token()  # the broker's credential is the token; the header never carries it
        self._header_bytes = self.header.encode()
        self.backoff_initial_s, self.backoff_max_s = backoff_initial_s, backoff_max_s
        self.reconnect_wait_s, self.connect_timeout_s = reconnect_wait_s, connect_timeout_s
        self.reply_timeout_s, self.check_every_s, self.pending_bytes = reply_timeout_s, check_every_s, pending_bytes
        self.stats = ClientStats()
        self.fatal: str | None = None
        self.session_ids: list[str] = []  # every session announced and accepted, in order
        self.streaming = threading.Event()
        self._settled = threading.Event()
        self._queue: collections.deque = collections.deque(maxlen=queue_size)
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None
        self._closing = False
        self._thread = threading.Thread(target=self._thread_main, name="broker-publisher", daemon=True)
        self._started = threading.Event()

    # ---- capture side -----------------------------------------------------------------
    def start(self) -> "BrokerPublisher":
        self._thread.start()
        self._started.wait()
        return self

    def wait_streaming(self, timeout_s: float) -> bool:
        self._settled.wait(timeout_s)
        return self.streaming.is_set()

    def submit(self, frame: bytes, captured: float | None = None) -> None:
        """Queue one frame; never blocks (drops the oldest when full, everything while not streaming)."""
        if self.fatal is not None:
            return
        with self._lock:
            queued = queue_frame(self._queue, self.stats, self.streaming.is_set(), frame, captured)
        if queued:
            self._poke()

    def close(self, drain_timeout_s: float = 2.0) -> None:
        """Publish what is queued and the session's end (up to the timeout), then disconnect."""
        self._closing = True
        self._poke()
        self._thread.join(timeout=drain_timeout_s + self.connect_timeout_s + 1.0)
        if self._thread.is_alive() and self._loop is not None:  # the broker is stuck: give up on it
            self._loop.call_soon_threadsafe(self._cancel_all)
            self._thread.join(timeout=2.0)

    def failure(self) -> str | None:
        if self.fatal is not None:
            return self.fatal
        if self.stats.connections:
            return None
        if self.stats.rejects:
            return f"nothing was streamed: the synthesizer answered {self.stats.rejects[-1]}"
        return f"nothing was streamed: no synthesizer took the session through the broker at {self.url}"

    def _poke(self) -> None:
        loop, wake = self._loop, self._wake
        if loop is not None and wake is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(wake.set)
            except RuntimeError:  # the loop closed in between
                pass

    # ---- the publisher's thread -------------------------------------------------------
    def _thread_main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop, self._wake = loop, asyncio.Event()
        self._started.set()
        try:
            loop.run_until_complete(self._main())
        except asyncio.CancelledError:
            pass
        finally:
            self.streaming.clear()
            self._settled.set()
            loop.close()

    def _cancel_all(self) -> None:
        for task in asyncio.all_tasks(self._loop):
            task.cancel()

    async def _main(self) -> None:
        from analyzer.broker_connection import BrokerConnection

        name = f"ninebyte analyzer {self.header.session_name or ''}".strip()
        connection = BrokerConnection(self.url, name=name, token=self.token, tls=self.tls,
                                      reconnect_wait_s=self.reconnect_wait_s, connect_timeout_s=self.connect_timeout_s,
                                      pending_bytes=self.pending_bytes, on_change=self._wake.set)
        try:
            if not await connection.open(lambda: self._closing):
                self._refused_if(connection.fatal)
                return
            await self._sessions(connection)
        finally:
            self._refused_if(connection.fatal)
            await connection.close()

    def _refused_if(self, why: str | None) -> None:
        if why and self.fatal is None:
            self.fatal = why
            log.error("%s; publishing stops (analysis and recording go on)", why)
        self._settled.set()

    async def _sessions(self, connection) -> None:
        backoff = Backoff(self.backoff_initial_s, self.backoff_max_s)
        while not self._closing and connection.fatal is None:
            if not connection.connected:
                await self._wait(None)  # woken by a reconnection (or the close)
                continue
            delay = backoff.after(await self._session(connection.nc))
            if delay is None:
                return
            if delay:
                await self._wait(delay)

    async def _wait(self, timeout: float | None) -> None:
        self._wake.clear()
        if self._closing:
            return
        try:
            await asyncio.wait_for(self._wake.wait(), timeout)
        except asyncio.TimeoutError:
            pass

    async def _session(self, nc) -> Outcome:
        """Announce a fresh session and stream it to its end."""
        import nats.errors

        subjects = SessionSubjects(new_session_id(self.header.session_name))
        self.stats.attempts += 1
        try:
            answer = await nc.request(subjects.announce, self._header_bytes, timeout=self.reply_timeout_s)
            reply = decode_reply(answer.data)
        except nats.errors.NoRespondersError:
            log.debug("no synthesizer with room listens on the broker")
            return Outcome.UNREACHABLE
        except (nats.errors.TimeoutError, asyncio.TimeoutError):
            log.warning("no synthesizer answered the session's announcement within %.1f s", self.reply_timeout_s)
            return Outcome.LOST
        except (nats.errors.Error, ProtocolError) as exc:
            log.warning("announcing the session failed: %s", exc)
            return Outcome.LOST
        if isinstance(reply, Reject):
            return self._rejected(reply)
        responder = await nc.subscribe(subjects.publisher, cb=_answer_empty)
        try:
            return await self._stream(nc, subjects)
        except nats.errors.Error as exc:
            log.warning("broker connection lost mid-session: %s", exc)
            return Outcome.LOST
        finally:
            self.streaming.clear()
            try:
                await responder.unsubscribe()
            except nats.errors.Error:
                pass

    def _rejected(self, reply: Reject) -> Outcome:
        why = judge_reject(reply, self.stats, log)
        if why is None:
            return Outcome.BUSY
        self._refused_if(why)
        return Outcome.REFUSED

    async def _stream(self, nc, subjects: SessionSubjects) -> Outcome:
        await nc.publish(subjects.session, self._header_bytes)
        with self._lock:
            self._queue.clear()  # nothing stale: the session starts live
            self.streaming.set()
        self.stats.connections += 1
        self.session_ids.append(subjects.id)
        self._settled.set()
        log.info("session %s accepted through the broker at %s", subjects.id, self.url)
        watch = asyncio.ensure_future(self._watch_renderer(nc, subjects))
        index = 0
        try:
            while True:
                batch = self._take()
                if batch:
                    index = await self._publish(nc, subjects, index, batch)
                    continue
                if self._closing:
                    await nc.publish(subjects.session, encode_end("the analyzer finished"))
                    await nc.flush(timeout=2)
                    return Outcome.CLOSED
                if watch.done():
                    return watch.result()
                if not nc.is_connected:
                    log.warning("broker connection lost; session %s is over", subjects.id)
                    return Outcome.LOST
                await self._wait(0.2)
        finally:
            watch.cancel()

    def _take(self) -> list:
        with self._lock:
            batch = list(self._queue)
            self._queue.clear()
        return batch

    async def _publish(self, nc, subjects: SessionSubjects, index: int, batch: list) -> int:
        for start in range(0, len(batch), MAX_FRAMES_PER_MESSAGE):
            part = batch[start:start + MAX_FRAMES_PER_MESSAGE]
            await nc.publish(subjects.session, encode_frames(index, b"".join(f for f, _ in part)))
            index += len(part)
        self.stats.record_sent(batch)
        return index

    async def _watch_renderer(self, nc, subjects: SessionSubjects) -> Outcome:
        """Ends (ENDED) once the session's renderer is gone: no responders at once, or
        `MISSED_CHECKS` checks in a row unanswered."""
        import nats.errors

        missed = 0
        while True:
            await asyncio.sleep(self.check_every_s)
            if not nc.is_connected:
                continue  # the stream loop sees the lost connection
            try:
                answer = await nc.request(subjects.renderer, b"", timeout=2.0)
                missed = 0
                log.debug("renderer of %s has %s frames", subjects.id, decode_count(answer.data))
            except nats.errors.NoRespondersError:
                log.warning("the renderer of session %s is gone; announcing a fresh session", subjects.id)
                self._wake.set()
                return Outcome.ENDED
            except (nats.errors.TimeoutError, asyncio.TimeoutError):
                missed += 1
                if missed >= MISSED_CHECKS:
                    log.warning("the renderer of session %s has not answered %d checks; announcing a fresh session",
                                subjects.id, missed)
                    self._wake.set()
                    return Outcome.ENDED
            except nats.errors.Error:
                continue


async def _answer_empty(msg) -> None:
    """The analyzer's side of the liveness check: answering at all says "still here"."""
    try:
        await msg.respond(b"")
    except Exception:  # noqa: BLE001 -- the connection went away: the check fails on its own
        pass
