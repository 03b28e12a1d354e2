"""Which broker sessions are live, for viewers that watch through the broker (the browser's
`NatsTransport`, synthesizer/web/static/transport.js).

A `synthesizer.events.SessionListener` on the server's events: for each session this synthesizer
took from the broker it publishes, as JSON,

* on `protocol.broker.LIVE_OPENED`: ``{"id", "name", "source", "fps", "opened_at", "frames",
  "header", "renderer"}`` (``header``: the session header's bytes in base64, as the analyzer
  published them: a viewer that joins late decodes the frames with it);
* on `protocol.broker.LIVE_CLOSED`: ``{"id", "reason"}``;

and answers `protocol.broker.LIVE_LIST` with ``{"renderer", "sessions": [...]}``.  Every
synthesizer answers: a viewer gathers the answers for a moment and takes their union (a renderer
that was killed simply stops appearing in it).  Sessions that came over TCP are not listed: their
frames are not on the broker.
"""

from __future__ import annotations

import base64
import json
import logging

from protocol.broker import LIVE_CLOSED, LIVE_LIST, LIVE_OPENED

from ..events import SessionInfo

log = logging.getLogger(__name__)


class LiveDirectory:
    def __init__(self, intake, renderer: str):
        self.intake, self.renderer = intake, renderer
        self._live: dict[str, dict] = {}
        self._list_sub = None

    async def start(self) -> None:
        """Answer list requests once the broker is there (nats-py keeps the subscription across reconnects)."""
        await self.intake.wait_connected()
        self._list_sub = await self.intake.nc.subscribe(LIVE_LIST, cb=self._answer_list)

    def sessions(self) -> list[dict]:
        return list(self._live.values())

    # ---- session events (on the server's loop; never block) ----------------------------
    def session_opened(self, info: SessionInfo) -> None:
        if info.session_id not in self.intake.claims:
            return  # a TCP session: its frames are not on the broker
        h = info.header
        entry = {"id": info.session_id, "name": h.session_name, "source": h.source, "fps": h.fps,
                 "opened_at": info.opened_at, "frames": 0, "header": base64.b64encode(info.raw).decode("ascii"),
                 "renderer": self.renderer}
        self._live[info.session_id] = entry
        self._publish(LIVE_OPENED, entry)

    def session_frame(self, session_id: str, index: int, raw: bytes) -> None:
        entry = self._live.get(session_id)
        if entry is not None:
            entry["frames"] += 1

    def session_closed(self, session_id: str, reason: str) -> None:
        if self._live.pop(session_id, None) is not None:
            self._publish(LIVE_CLOSED, {"id": session_id, "reason": reason})

    # ---- the broker -------------------------------------------------------------------
    def _publish(self, subject: str, message: dict) -> None:
        nc = self.intake.nc
        if nc is not None and nc.is_connected:
            self.intake.spawn(_quietly(nc.publish(subject, json.dumps(message).encode())))

    async def _answer_list(self, msg) -> None:
        if msg.reply:
            await _quietly(msg.respond(json.dumps({"renderer": self.renderer, "sessions": self.sessions()}).encode()))


async def _quietly(coro) -> None:
    try:
        await coro
    except Exception:  # noqa: BLE001 -- a viewer's list is refreshed again; a lost broker is logged elsewhere
        log.debug("publishing the live list failed", exc_info=True)
