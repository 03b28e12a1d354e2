"""The browser viewer's server: the page over HTTP and each live session's wire bytes over a WebSocket.

One `websockets` server does both: ``process_request`` answers plain GETs (`files.Files`, the
avatar GLB, ``/sessions.json``), ``/ws`` upgrades.  The page rebuilds the face itself; this
server only forwards bytes.  It is a `synthesizer.events.SessionListener`: the synthesizer
server calls it on its loop with every session's header and frames.

The WebSocket, per page (server -> page unless said):

* text ``{"type": "sessions", "sessions": [{id, name, source, fps, opened_at, frames}, ...]}``
  (oldest first) on connect and whenever a session opens or ends;
* page -> server text ``{"watch": "<session id>", "seq": n}`` (``null`` to stop); answered by text
  ``{"type": "watching", "session": id, "seq": n}`` (``seq`` echoed: the page ignores the answer
  to a request it has since replaced), then one binary message holding the session header
  exactly as the analyzer sent it, then binary frame messages: u32 little-endian index of the
  first frame, then one or more frames' wire bytes back to back (consecutive indices; the
  header says how long a frame is);
* text ``{"type": "ended", "session": id, "reason": ...}`` when the watched session ends;
  ``{"type": "error", "message": ...}`` for a request that cannot be served.

A page that cannot keep up loses the oldest queued frames (``backlog`` per page), never the
newest, and never slows the session: frames are independent (no frame depends on another), so
the newest one is always drawable.
"""

from __future__ import annotations

import asyncio
import json
import logging
import struct
from collections import deque
from http import HTTPStatus
from urllib.parse import urlsplit

from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from ..access import BASIC_CHALLENGE, http_authorized
from ..events import SessionInfo
from .files import Files, check_installed

log = logging.getLogger(__name__)
_INDEX = struct.Struct("<I")
AVATAR_PATH = "/avatar.glb"


class _Viewer:
    """One page's connection: what it watches and the frames queued for it."""

    def __init__(self, connection: ServerConnection, backlog: int):
        self.connection = connection
        self.watching: str | None = None
        self.outbox: deque[tuple[int, bytes]] = deque(maxlen=backlog)
        self.control: deque[str | bytes] = deque()  # JSON and header messages, never dropped
        self.wake = asyncio.Event()
        self.dropped = 0

    def queue_frame(self, index: int, raw: bytes) -> None:
        if len(self.outbox) == self.outbox.maxlen:
            self.dropped += 1
        self.outbox.append((index, raw))
        self.wake.set()

    def queue_control(self, message: str | bytes) -> None:
        """Queue a message that is never dropped, after the frames already queued (order is kept)."""
        self.control.extend(self._batches())
        self.control.append(message)
        self.wake.set()

    def next_messages(self) -> list[str | bytes]:
        """Everything queued, in order: control messages, then the frames batched by consecutive index."""
        out: list[str | bytes] = list(self.control)
        self.control.clear()
        return out + self._batches()

    def _batches(self) -> list[bytes]:
        out: list[bytes] = []
        batch, first, last = bytearray(), None, None
        while self.outbox:
            index, raw = self.outbox.popleft()
            if first is not None and index != last + 1:
                out.append(_INDEX.pack(first) + batch)
                batch, first = bytearray(), None
            if first is None:
                first = index
            batch += raw
            last = index
        if first is not None:
            out.append(_INDEX.pack(first) + batch)
        return out


class _Live:
    def __init__(self, info: SessionInfo):
        self.info, self.frames = info, 0

    def summary(self) -> dict:
        h = self.info.header
        return {"id": self.info.session_id, "name": h.session_name, "source": h.source, "fps": h.fps,
                "opened_at": self.info.opened_at, "frames": self.frames}


class WebViewer:
    """Serves the viewer page on HOST:PORT (0: any free port; `port` tells which after `start`)."""

    def __init__(self, avatar_glb: bytes, host: str = "127.0.0.1", port: int = 0, *, backlog: int = 30,
                 max_viewers: int = 256, token: str | None = None, tls=None):
        self.host, self.port = host, port
        # Beyond loopback the server gives its token: every request (the page, /ws) must carry it
        # (HTTP Basic, `synthesizer.access`); tls (an ssl.SSLContext) makes it https/wss.
        self._token, self._tls = token, tls
        self.backlog, self.max_viewers = backlog, max_viewers
        self.files = Files({AVATAR_PATH: (avatar_glb, "model/gltf-binary")})
        self._live: dict[str, _Live] = {}
        self._viewers: set[_Viewer] = set()
        self._server = None

    # --- lifecycle -----------------------------------------------------------------------
    async def start(self) -> None:
        check_installed()
        self._server = await serve(self._handle, self.host, self.port, process_request=self._http,
                                   compression=None, max_size=4096, open_timeout=10, ssl=self._tls)
        self.port = self._server.sockets[0].getsockname()[1]
        log.info("web viewer on %s://%s:%d/", "https" if self._tls else "http", self.host, self.port)

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()  # closes every page's connection too
            await self._server.wait_closed()
            self._server = None

    # --- session events (called on the server's loop) -----------------------------------
    def session_opened(self, info: SessionInfo) -> None:
        self._live[info.session_id] = _Live(info)
        self._announce()

    def session_frame(self, session_id: str, index: int, raw: bytes) -> None:
        live = self._live.get(session_id)
        if live is None:
            return
        live.frames += 1
        for viewer in self._viewers:
            if viewer.watching == session_id:
                viewer.queue_frame(index, raw)

    def session_closed(self, session_id: str, reason: str) -> None:
        if self._live.pop(session_id, None) is None:
            return
        ended = json.dumps({"type": "ended", "session": session_id, "reason": reason})
        for viewer in self._viewers:
            if viewer.watching == session_id:
                viewer.watching = None
                viewer.queue_control(ended)
        self._announce()

    def sessions(self) -> list[dict]:
        return [live.summary() for live in self._live.values()]

    def _announce(self) -> None:
        message = json.dumps({"type": "sessions", "sessions": self.sessions()})
        for viewer in self._viewers:
            viewer.queue_control(message)

    # --- HTTP ------------------------------------------------------------------------------
    def _http(self, connection: ServerConnection, request: Request) -> Response | None:
        if not http_authorized(self._token, request.headers.get("Authorization")):
            refused = connection.respond(HTTPStatus.UNAUTHORIZED, "this viewer needs the synthesizer's token\n")
            refused.headers["WWW-Authenticate"] = BASIC_CHALLENGE
            return refused
        path = urlsplit(request.path).path
        if path == "/ws":
            return None  # the WebSocket handshake goes on
        if path == "/sessions.json":
            return _response(json.dumps(self.sessions()).encode(), "application/json")
        found = self.files.get(path)
        if found is None:
            return connection.respond(HTTPStatus.NOT_FOUND, "not found\n")
        return _response(*found)

    # --- WebSocket -------------------------------------------------------------------------
    async def _handle(self, connection: ServerConnection) -> None:
        if len(self._viewers) >= self.max_viewers:
            await connection.close(1013, "too many viewers; try again later")
            return
        viewer = _Viewer(connection, self.backlog)
        self._viewers.add(viewer)
        viewer.queue_control(json.dumps({"type": "sessions", "sessions": self.sessions()}))
        sender = asyncio.create_task(self._send_loop(viewer))
        try:
            async for message in connection:
                self._on_request(viewer, message)
        except ConnectionClosed:
            pass
        finally:
            self._viewers.discard(viewer)
            sender.cancel()
            await asyncio.gather(sender, return_exceptions=True)

    def _on_request(self, viewer: _Viewer, message: str | bytes) -> None:
        try:
            request = json.loads(message)
            target = request["watch"]
            if target is not None and not isinstance(target, str):
                raise TypeError
        except (ValueError, TypeError, KeyError):
            viewer.queue_control(json.dumps({"type": "error", "message": 'expected {"watch": "<session id>"}'}))
            return
        viewer.outbox.clear()
        viewer.watching = None
        if target is None:
            return
        live = self._live.get(target)
        if live is None:
            viewer.queue_control(json.dumps({"type": "error", "message": f"no live session {target!r}"}))
            return
        viewer.watching = target
        viewer.queue_control(json.dumps({"type": "watching", "session": target, "seq": request.get("seq")}))
        viewer.queue_control(live.info.raw)

    @staticmethod
    async def _send_loop(viewer: _Viewer) -> None:
        try:
            while True:
                await viewer.wake.wait()
                viewer.wake.clear()
                for message in viewer.next_messages():
                    await viewer.connection.send(message)  # waits while the page's socket is full
        except ConnectionClosed:
            pass


def _response(body: bytes, content_type: str) -> Response:
    headers = Headers([("Content-Type", content_type), ("Content-Length", str(len(body))),
                       ("Cache-Control", "no-cache")])
    return Response(HTTPStatus.OK, "OK", headers, body)
