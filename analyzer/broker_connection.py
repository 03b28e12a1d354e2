"""The analyzer's connection to the broker: nats-py's client, opened until it is there or cannot be.

nats-py reconnects by itself (`protocol.broker.client_options`: for ever, every ``reconnect_wait_s``)
and resubscribes; this only says whether it is connected now, calls ``on_change`` whenever that
changes, and turns the errors no retry can help (refused credentials, an untrusted certificate)
into ``fatal``, one line for the user.
"""

from __future__ import annotations

import asyncio
import logging
import ssl
from collections.abc import Callable

from protocol.broker import BrokerUrl, client_options, fatal_connect_error

log = logging.getLogger(__name__)


class BrokerConnection:
    def __init__(self, url: BrokerUrl, *, name: str, token: str | None = None, tls: ssl.SSLContext | None = None,
                 reconnect_wait_s: float = 1.0, connect_timeout_s: float = 2.0, pending_bytes: int = 64 * 1024,
                 on_change: Callable[[], None] = lambda: None):
        self.url = url
        self.options = client_options(url, name=name, token=token, tls=tls, reconnect_wait_s=reconnect_wait_s,
                                      connect_timeout_s=connect_timeout_s, pending_bytes=pending_bytes)
        self.on_change = on_change
        self.nc = None
        self.fatal: str | None = None
        self._warned = False

    @property
    def connected(self) -> bool:
        return self.nc is not None and self.nc.is_connected

    async def open(self, stop: Callable[[], bool]) -> bool:
        """Connect (retrying); False once ``stop()`` is true or the failure is fatal."""
        from nats.aio.client import Client

        nc = Client()
        task = asyncio.ensure_future(nc.connect(**self.options, error_cb=self._error, disconnected_cb=self._lost,
                                                reconnected_cb=self._back))
        while not task.done():
            await asyncio.wait({task}, timeout=0.2)
            if not task.done() and (stop() or self.fatal is not None):
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)
                await _quietly_close(nc)
                return False
        if task.exception() is not None:
            self.fatal = self.fatal or f"cannot connect to the broker at {self.url}: {task.exception()}"
            return False
        self.nc = nc
        log.info("connected to the broker at %s", self.url)
        return True

    async def close(self) -> None:
        if self.nc is not None:
            nc, self.nc = self.nc, None  # our own close: not a lost broker
            await _quietly_close(nc)

    async def _error(self, exc: Exception) -> None:
        why = fatal_connect_error(exc)
        if why is not None:
            self.fatal = self.fatal or why
            self.on_change()
        elif not self._warned:
            self._warned = True  # once: the broker may stay away a long time; a line per retry helps no one
            log.warning("broker at %s: %s (retrying; analysis and recording go on)", self.url, exc or type(exc).__name__)

    async def _lost(self) -> None:
        if self.nc is not None:
            log.warning("lost the broker at %s; reconnecting (analysis and recording go on)", self.url)
        self.on_change()

    async def _back(self) -> None:
        self._warned = False
        log.info("reconnected to the broker at %s", self.url)
        self.on_change()


async def _quietly_close(nc) -> None:
    try:
        await asyncio.wait_for(nc.close(), 3.0)
    except Exception:  # noqa: BLE001 -- closing a connection that is already broken
        pass
