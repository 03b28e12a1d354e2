"""Claiming sessions from the broker: the synthesizers' queue group shares the announcements.

`BrokerIntake` holds this synthesizer's connection to the broker.  It is a member of the queue group
`protocol.broker.QUEUE_GROUP` on ``ninebyte.announce.*`` while the server has room (a full server
leaves the group, so the broker offers its sessions to the others; one that fills up between two
announcements answers BUSY and the analyzer tries again).  For an announcement it takes, it

1. subscribes, alone (no queue group), to the session's subject and answers liveness checks on
   ``ninebyte.renderer.<id>`` — before any answer, so no frame can pass before it listens;
2. hands the pair of `link.SubjectReader` and `link.ReplyWriter` to the server
   (`SynthesizerServer.serve_stream`), which judges the header, opens the outputs, answers, and
   renders the session as it renders a TCP one;
3. unsubscribes when the session ends, whatever ended it (the analyzer's check then finds no
   renderer and announces a fresh session, to whichever synthesizer takes it).

A lost broker connection ends every session it feeds (each closes its video, as for a vanished
TCP peer); nats-py reconnects and rejoins the group by itself.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import ssl
from dataclasses import dataclass

from protocol.broker import (ANNOUNCE_WILDCARD, QUEUE_GROUP, BrokerUrl, SessionSubjects, client_options,
                             encode_count, fatal_connect_error, session_id_of)
from protocol.errors import RemoteProtocolError
from protocol.header import SessionHeader
from protocol.reply import Reject, RejectCode, reject_for

from ..handshake import BUSY_REASON
from .link import BACKLOG_FRAMES, ReplyWriter, SubjectReader

log = logging.getLogger(__name__)

ROOM_CHECK_S = 1.0  # how often a full server looks whether a TCP session's end made room again
FIRST_CONNECT_S = 5.0  # how long `start` waits for the broker before serving without it (it keeps trying)


class BrokerRefused(Exception):
    """The broker cannot be used with these settings (credentials, TLS): one line for the user."""


@dataclass
class _Claim:
    reader: SubjectReader
    subscriptions: tuple
    task: asyncio.Task | None = None


class BrokerIntake:
    """Feeds `server` the sessions this synthesizer takes from the broker at ``url``."""

    def __init__(self, server, url: BrokerUrl, *, token: str | None = None, tls: ssl.SSLContext | None = None,
                 name: str = "ninebyte synthesizer", reconnect_wait_s: float = 1.0,
                 backlog_frames: int = BACKLOG_FRAMES):
        self.server, self.url, self.backlog_frames = server, url, backlog_frames
        self.options = client_options(url, name=name, token=token, tls=tls, reconnect_wait_s=reconnect_wait_s,
                                      pending_bytes=1 << 20)
        self.nc = None
        self.fatal: str | None = None
        self.claims: dict[str, _Claim] = {}
        self.lost_frames = 0  # over every session (`SubjectReader.lost`)
        self._announce = None  # the queue subscription while in the group
        self._accepting = True
        self._connect: asyncio.Task | None = None
        self._room_task: asyncio.Task | None = None
        self._connected = asyncio.Event()
        self._room_lock = asyncio.Lock()
        self._background: set[asyncio.Task] = set()  # fire-and-forget steps, held until done

    # ---- lifecycle --------------------------------------------------------------------
    async def start(self) -> None:
        """Connect (waiting up to `FIRST_CONNECT_S`; later the connection keeps being retried) and
        join the group; `BrokerRefused` if no retry can help."""
        from nats.aio.client import Client

        self.nc = Client()
        self._connect = asyncio.ensure_future(self.nc.connect(
            **self.options, error_cb=self._error, disconnected_cb=self._lost, reconnected_cb=self._back))
        deadline = asyncio.get_running_loop().time() + FIRST_CONNECT_S
        while not self._connect.done() and self.fatal is None and asyncio.get_running_loop().time() < deadline:
            await asyncio.wait({self._connect}, timeout=0.1)
        if self.fatal is not None:
            await self._abandon()
            raise BrokerRefused(self.fatal)
        if not self._connect.done():
            log.warning("no broker at %s yet; taking its sessions once it is there", self.url)
        self._connect.add_done_callback(lambda _: self.spawn(self._on_connected()))
        self._room_task = self.spawn(self._watch_room())

    def spawn(self, coro) -> asyncio.Task:
        """Run ``coro`` on its own, held until it is done (the loop keeps only weak references)."""
        task = asyncio.ensure_future(coro)
        self._background.add(task)
        task.add_done_callback(self._background.discard)
        return task

    async def wait_connected(self) -> None:
        await self._connected.wait()

    async def stop_taking(self) -> None:
        """Leave the group for good: no new session (before the server closes its sessions)."""
        self._accepting = False
        async with self._room_lock:
            await self._leave()

    async def close(self) -> None:
        """After the server has closed its sessions: drop the connection."""
        self._accepting = False
        if self._room_task is not None:
            self._room_task.cancel()
        await self._abandon()

    async def _abandon(self) -> None:
        self._connected.clear()  # our own close: not a lost broker
        if self._connect is not None and not self._connect.done():
            self._connect.cancel()
            await asyncio.gather(self._connect, return_exceptions=True)
        if self.nc is not None:
            try:
                await asyncio.wait_for(self.nc.close(), 3.0)
            except Exception:  # noqa: BLE001 -- a connection that is already broken
                pass

    # ---- the connection's callbacks ---------------------------------------------------
    async def _on_connected(self) -> None:
        if self._connect.cancelled() or self._connect.exception() is not None:
            return
        log.info("taking sessions from the broker at %s (queue group %s)", self.url, QUEUE_GROUP)
        self._connected.set()
        await self._fit_room()

    async def _error(self, exc: Exception) -> None:
        why = fatal_connect_error(exc)
        if why is not None and self.fatal is None:
            self.fatal = why
            log.error("broker at %s: %s", self.url, why)
        else:
            log.debug("broker at %s: %r", self.url, exc)

    async def _lost(self) -> None:
        if self._connected.is_set():
            log.warning("lost the broker at %s: its %d session(s) end; reconnecting", self.url, len(self.claims))
        self._connected.clear()
        for claim in self.claims.values():
            claim.reader.fail(ConnectionResetError("lost the broker connection"))

    async def _back(self) -> None:
        log.info("reconnected to the broker at %s", self.url)
        self._connected.set()
        await self._fit_room()

    # ---- the queue group --------------------------------------------------------------
    async def _fit_room(self) -> None:
        """In the group exactly while accepting and the server has room."""
        async with self._room_lock:  # one change at a time: never two memberships
            if self._accepting and self.server.has_room() and self._connected.is_set():
                if self._announce is None:
                    self._announce = await self.nc.subscribe(ANNOUNCE_WILDCARD, queue=QUEUE_GROUP,
                                                             cb=self._on_announce)
            else:
                await self._leave()

    async def _leave(self) -> None:
        sub, self._announce = self._announce, None
        if sub is not None:
            try:
                await sub.unsubscribe()
            except Exception:  # noqa: BLE001 -- the connection is gone: so is the subscription
                pass

    async def _watch_room(self) -> None:
        while True:
            await asyncio.sleep(ROOM_CHECK_S)
            try:
                await self._fit_room()
            except Exception:  # noqa: BLE001 -- a broker hiccup: the next check tries again
                log.debug("fitting the queue group to the room failed", exc_info=True)

    # ---- one announcement -------------------------------------------------------------
    async def _on_announce(self, msg) -> None:
        # A task of its own: leaving the group cancels the subscription's task, never a claim half made.
        self.spawn(self._claim(msg))

    async def _claim(self, msg) -> None:
        try:
            sid = session_id_of(msg.subject)
            header = SessionHeader.decode(msg.data)
        except RemoteProtocolError as exc:
            await _respond(msg, reject_for(exc))
            return
        refusal = self._refusal(sid)
        if refusal is not None:
            await _respond(msg, refusal)
            self.spawn(self._fit_room())
            return
        subjects = SessionSubjects(sid)
        reader = SubjectReader(msg.data, header.frame_bytes, lambda: self._analyzer_there(subjects),
                               backlog_frames=self.backlog_frames)
        claim = _Claim(reader, ())
        self.claims[sid] = claim
        try:
            claim.subscriptions = (
                await self.nc.subscribe(subjects.session, cb=functools.partial(_deliver, reader)),
                await self.nc.subscribe(subjects.renderer, cb=functools.partial(_answer_count, reader)),
            )
        except Exception as exc:  # noqa: BLE001 -- the broker went away meanwhile: the analyzer tries again
            log.warning("could not take session %s: %s", sid, exc)
            self._release(sid)
            return
        writer = ReplyWriter(functools.partial(self._answer, msg), ("broker", str(self.url)),
                             on_close=lambda: self._release(sid))
        # the broker has checked the analyzer's credential (its token): the header carries none
        claim.task = self.spawn(self.server.serve_stream(reader, writer, session_id=sid, authenticated=True))
        claim.task.add_done_callback(lambda _: self._release(sid))
        self.spawn(self._fit_room())

    async def _answer(self, msg, reply: bytes) -> None:
        """Answer an announcement and see it written (nats-py buffers until its flusher runs; the
        session's next step may keep the loop busy a while, as a render process starts)."""
        await msg.respond(reply)
        await self.nc.flush(timeout=2)

    def _refusal(self, sid: str) -> Reject | None:
        if not self._accepting:
            return Reject(RejectCode.BUSY, "the synthesizer is shutting down; try again")
        if sid in self.claims or any(self.server.config.out_dir.glob(f"{sid}.*")):
            return Reject(RejectCode.MALFORMED, f"session id {sid} is already in use")
        if not self.server.has_room():
            return Reject(RejectCode.BUSY, BUSY_REASON)
        return None

    async def _analyzer_there(self, subjects: SessionSubjects) -> bool:
        import nats.errors

        try:
            await self.nc.request(subjects.publisher, b"", timeout=1.0)
        except nats.errors.NoRespondersError:
            return False
        except Exception:  # noqa: BLE001 -- no answer in time, or no broker: not proof it is gone
            pass
        return True

    def _release(self, sid: str) -> None:
        """The session ended: drop its subscriptions (once) and take its room back."""
        claim = self.claims.pop(sid, None)
        if claim is None:
            return
        self.lost_frames += claim.reader.lost
        if claim.reader.lost:
            log.warning("session %s: %d frames lost in transit", sid, claim.reader.lost)
        self.spawn(self._unsubscribe(claim.subscriptions))

    async def _unsubscribe(self, subscriptions) -> None:
        for sub in subscriptions:
            try:
                await sub.unsubscribe()
            except Exception:  # noqa: BLE001 -- the connection is gone: so is the subscription
                pass
        await self._fit_room()


async def _deliver(reader: SubjectReader, msg) -> None:
    reader.deliver(msg.data)


async def _answer_count(reader: SubjectReader, msg) -> None:
    """The renderer's side of the liveness check: still here, with this many frames."""
    try:
        await msg.respond(encode_count(reader.received))
    except Exception:  # noqa: BLE001 -- the connection went away: the check fails on its own
        pass


async def _respond(msg, reply) -> None:
    try:
        await msg.respond(reply.encode())
    except Exception:  # noqa: BLE001 -- the analyzer times out and tries again
        log.debug("could not answer an announcement", exc_info=True)
