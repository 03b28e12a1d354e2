"""Helpers for the broker tests: a real nats-server on loopback ports, synthesizers that take sessions
from it, and a tap that records every message of the sessions' subjects."""

from __future__ import annotations

import asyncio
import json
import shutil
import signal
import subprocess
import threading
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from loopback_helpers import free_port, listening, start_serve, stop_serve, wait_until

NATS_SERVER = shutil.which("nats-server") or "/usr/sbin/nats-server"
needs_nats = pytest.mark.skipif(not Path(NATS_SERVER).exists(),
                                reason="nats-server is not installed (make setup installs Debian's nats-server as root)")


@dataclass
class NatsServer:
    """``nats-server -c CONF`` on 127.0.0.1 ports of its own (kept across `restart`)."""

    folder: Path
    token: str | None = None
    tls: tuple[Path, Path] | None = None  # (cert, key)
    websocket: bool = False
    port: int = field(default_factory=free_port)
    monitor_port: int = field(default_factory=free_port)
    ws_port: int = field(default_factory=free_port)
    proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"{'tls' if self.tls else 'nats'}://127.0.0.1:{self.port}"

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.ws_port}"

    def config(self) -> str:
        lines = [f"listen: 127.0.0.1:{self.port}", f"http: 127.0.0.1:{self.monitor_port}"]
        if self.token:
            lines.append(f'authorization {{ token: "{self.token}" }}')
        if self.tls:
            lines.append(f'tls {{ cert_file: "{self.tls[0]}", key_file: "{self.tls[1]}" }}')
        if self.websocket:
            lines.append(f'websocket {{ listen: "127.0.0.1:{self.ws_port}", no_tls: true }}')
        return "\n".join(lines) + "\n"

    def start(self) -> "NatsServer":
        self.folder.mkdir(parents=True, exist_ok=True)
        conf = self.folder / "nats.conf"
        conf.write_text(self.config())
        self.proc = subprocess.Popen([NATS_SERVER, "-c", str(conf)], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        wait_until(lambda: self.proc.poll() is not None or listening(self.port), 20, "nats-server to listen")
        assert self.proc.poll() is None, self.proc.stdout.read()
        return self

    def stop(self, sig=signal.SIGTERM) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()
        self.proc = None

    def restart(self) -> None:
        self.stop()
        self.start()

    def queue_members(self, subject: str = "ninebyte.announce.*") -> int:
        """How many clients are in a queue group on ``subject`` now (the broker's own monitoring)."""
        with urllib.request.urlopen(f"http://127.0.0.1:{self.monitor_port}/subsz?subs=1", timeout=5) as r:
            subs = json.load(r).get("subscriptions_list") or []
        return sum(1 for s in subs if s.get("subject") == subject and s.get("qgroup"))


@dataclass
class BrokerSynthesizer:
    """``python -m synthesizer serve --nats URL`` as a child process."""

    broker: NatsServer
    out: Path
    extra: list[str] = field(default_factory=list)
    proc: subprocess.Popen | None = None

    def start(self) -> "BrokerSynthesizer":
        """Started once the queue group has grown: no other member may join or leave meanwhile."""
        before = self.broker.queue_members()
        self.proc = start_serve(["--nats", self.broker.url, "--out", str(self.out), "--size", "160x120", *self.extra],
                                lambda: self.broker.queue_members() > before, "the synthesizer to join the queue group")
        return self

    def stop(self, sig=signal.SIGINT, timeout: float = 60) -> str:
        out, self.proc = stop_serve(self.proc, sig, timeout), None
        return out


class Tap:
    """Every message of every session's subject (``ninebyte.session.*``), as a viewer would see them:
    ``messages[session_id]`` is the list of payloads in arrival order."""

    def __init__(self, url: str, token: str | None = None):
        self.url, self.token = url, token
        self.messages: dict[str, list[bytes]] = {}
        self._ready = threading.Event()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True)

    def start(self) -> "Tap":
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self._subscribe(), self._loop).result(20)
        return self

    async def _subscribe(self) -> None:
        import nats

        self.nc = await nats.connect(self.url, token=self.token)

        async def record(msg):
            self.messages.setdefault(msg.subject.rpartition(".")[2], []).append(bytes(msg.data))

        await self.nc.subscribe("ninebyte.session.*", cb=record)
        await self.nc.flush()

    def close(self) -> None:
        asyncio.run_coroutine_threadsafe(self.nc.close(), self._loop).result(20)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)
