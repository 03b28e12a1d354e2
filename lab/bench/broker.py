"""``python -m lab.bench.broker``: sessions through a NATS broker vs direct TCP (prints figures).

A nats-server on a loopback port; the analyzer's own network sinks (`analyzer.client.StreamClient`,
`analyzer.publisher.BrokerPublisher`) send; the receiving end is

* the real synthesizer (`SynthesizerServer` with its TCP listener and `synthesizer.broker.BrokerIntake`,
  render threads at 160x120) for one session paced at 30 fps: the latency from ``submit`` to the
  frame decoded in the server's session (its `SessionEvents` frame hook), median and 95th percentile,
  and the frames rendered — the figure a user sees, added latency = broker minus TCP;
* the transport alone (the same sinks, the same decoder, the same broker adapter, no rendering) for
  a flood: every frame submitted one per message as fast as the sink takes them, the frames per
  second that arrive decoded (the broker receiver keeps a backlog as long as the flood: a live one
  keeps 64 frames and drops the oldest, `synthesizer.broker.link`).

Both clocks are this process's ``perf_counter``.  The machine's load average is printed with the
figures: on a shared machine they move with it.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import signal
import socket
import statistics
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from protocol.decoder import NEED_DATA, FrameReceived, StreamDecoder
from protocol.frame import encode_frame
from protocol.header import SessionHeader
from protocol.reply import Accept
from protocol.stats_json import write_stats_json


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _frames(n: int) -> list[bytes]:
    rng = np.random.default_rng(0)
    return [encode_frame(p, *a) for p, a in zip(rng.dirichlet(np.ones(6), n), rng.uniform(-30, 30, (n, 3)))]


class _Arrivals:
    """Per session, when each frame index arrived decoded (a `SessionEvents` listener, and the transport
    receivers' own record)."""

    def __init__(self) -> None:
        self.at: dict[str, dict[int, float]] = {}

    def session_opened(self, info) -> None:
        self.at.setdefault(info.session_id, {})

    def session_frame(self, session_id: str, index: int, raw: bytes) -> None:
        self.at.setdefault(session_id, {})[index] = time.perf_counter()

    def session_closed(self, session_id: str, reason: str) -> None:
        pass


class _CountingServer:
    """What `BrokerIntake` and a TCP connection hand a session to, less the rendering: judge nothing,
    answer Accept, decode every frame (the project's decoder), note when it arrived."""

    def __init__(self, out_dir: Path, arrivals: _Arrivals):
        self.config = type("Config", (), {"out_dir": out_dir})()
        self.arrivals = arrivals
        self._counter = 0

    def has_room(self) -> bool:
        return True

    async def serve_stream(self, reader, writer, session_id: str | None = None, authenticated: bool = False) -> None:
        self._counter += 1
        sid = session_id or f"tcp-{self._counter}"
        decoder, answered = StreamDecoder(), False
        try:
            while chunk := await reader.read(1 << 16):
                decoder.receive_data(chunk)
                while (event := decoder.next_event()) is not NEED_DATA:
                    if not answered:
                        writer.write(Accept().encode())
                        await writer.drain()
                        answered = True
                    elif isinstance(event, FrameReceived):
                        self.arrivals.session_frame(sid, event.index, event.raw)
        except (ConnectionError, OSError):
            pass
        finally:
            writer.close()


class _Loop:
    """An asyncio loop in a thread, for the receiving ends."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

    def run(self, coro, timeout: float = 60):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)


async def _start_receivers(kind: str, url, out: Path, arrivals: _Arrivals, backlog: int):
    """(TCP port, intake, server) for ``kind`` "system" (the real synthesizer) or "transport"."""
    from synthesizer.broker import BrokerIntake

    if kind == "system":
        from synthesizer.server import SynthesizerServer
        server = SynthesizerServer(out, "127.0.0.1", 0, width=160, height=120, workers="thread")
        server.events.add(arrivals)
        await server.start()
        port = server.port
    else:
        server = _CountingServer(out, arrivals)
        tcp = await asyncio.start_server(server.serve_stream, "127.0.0.1", 0)
        port = tcp.sockets[0].getsockname()[1]
        server.tcp = tcp
    intake = BrokerIntake(server, url, **({"backlog_frames": backlog} if kind == "transport" else {}))
    await intake.start()
    await intake.wait_connected()
    for _ in range(100):  # in the queue group
        if intake._announce is not None:
            break
        await asyncio.sleep(0.05)
    return port, intake, server


async def _stop_receivers(intake, server) -> None:
    await intake.stop_taking()
    if hasattr(server, "close"):
        await server.close()
    else:
        server.tcp.close()
    await intake.close()


def _send(path: str, port: int, url, header: SessionHeader, frames: list[bytes], fps: float | None) -> tuple[list[float], object]:
    """Submit ``frames`` through ``path`` ("tcp" or "broker"), paced at ``fps`` (None: one after another,
    each as soon as the sink thread has taken the last); the submit times and the sink."""
    if path == "tcp":
        from analyzer.client import StreamClient
        sink = StreamClient("127.0.0.1", port, header.encode(), queue_size=len(frames)).start()
    else:
        from analyzer.publisher import BrokerPublisher
        sink = BrokerPublisher(url, header, queue_size=len(frames)).start()
    assert sink.wait_streaming(20), f"{path}: no session"
    sent, start = [], time.perf_counter()
    for i, raw in enumerate(frames):
        if fps is not None:
            time.sleep(max(0.0, start + i / fps - time.perf_counter()))
        else:  # one frame a message: wait until the sink took the previous one
            while sink._queue:
                time.sleep(0)
        sent.append(time.perf_counter())
        sink.submit(raw, sent[-1])
    return sent, sink


def _measure(lp: _Loop, kind: str, path: str, url, frames: list[bytes], fps: float | None, fingerprint: bytes) -> dict:
    arrivals = _Arrivals()
    with tempfile.TemporaryDirectory() as out:
        # the transport's flood keeps every frame (a backlog as long as the flood), so it measures the rate
        # the broker path sustains, not how many frames a receiver behind would drop
        port, intake, server = lp.run(_start_receivers(kind, url, Path(out), arrivals, len(frames)))
        header = SessionHeader(fps or 30.0, fingerprint, session_name=f"bench-{path}")
        sent, sink = _send(path, port, url, header, frames, fps)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and sum(len(v) for v in arrivals.at.values()) < len(frames):
            time.sleep(0.01)
        sink.close()
        lp.run(_stop_receivers(intake, server))
    [got] = [v for v in arrivals.at.values() if v] or [{}]
    latency = sorted((got[i] - sent[i]) * 1000 for i in got)
    span = (max(got.values()) - sent[0]) if got else float("nan")
    return {"path": path, "receiver": kind, "frames": len(frames), "arrived": len(got), "lost": len(frames) - len(got),
            "fps_through": round(len(got) / span, 1) if got else 0.0,
            "latency_ms_median": round(statistics.median(latency), 3) if latency else None,
            "latency_ms_p95": round(latency[int(0.95 * (len(latency) - 1))], 3) if latency else None}


def _nats_server(port: int):
    exe = shutil.which("nats-server") or "/usr/sbin/nats-server"
    if not Path(exe).exists():
        return None
    proc = subprocess.Popen([exe, "-a", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(200):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.1).close()
            return proc
        except OSError:
            time.sleep(0.05)
    proc.kill()
    raise SystemExit("nats-server did not start")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.bench.broker", description=__doc__.split("\n")[0])
    ap.add_argument("--paced-frames", type=int, default=150, help="frames of the 30-fps session (default 150: 5 s)")
    ap.add_argument("--flood-frames", type=int, default=3000, help="frames of the flood (default 3000)")
    ap.add_argument("--json", default="out/bench/broker.json")
    args = ap.parse_args(argv)
    from protocol.broker import parse_broker_url
    from protocol.model import load_default_model

    port = _free_port()
    broker = _nats_server(port)
    if broker is None:
        print("lab.bench.broker: skipped: nats-server is not installed (make setup installs it as root)")
        return 0
    url = parse_broker_url(f"nats://127.0.0.1:{port}")
    fingerprint = load_default_model().fingerprint
    lp = _Loop()
    rows = []
    try:
        for path in ("tcp", "broker"):
            rows.append(_measure(lp, "system", path, url, _frames(args.paced_frames), 30.0, fingerprint))
        for path in ("tcp", "broker"):
            rows.append(_measure(lp, "transport", path, url, _frames(args.flood_frames), None, fingerprint))
    finally:
        lp.close()
        broker.send_signal(signal.SIGTERM)
        broker.wait(10)
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"sessions through the broker vs direct TCP (load average {load}; {os.cpu_count()} cores)")
    print(f"{'receiver':<10} {'path':<7} {'frames':>6} {'arrived':>7} {'lost':>5} {'fps through':>11} "
          f"{'latency ms median':>17} {'p95':>8}")
    for r in rows:
        print(f"{r['receiver']:<10} {r['path']:<7} {r['frames']:>6} {r['arrived']:>7} {r['lost']:>5} "
              f"{r['fps_through']:>11} {r['latency_ms_median']!s:>17} {r['latency_ms_p95']!s:>8}")
    paced = {r["path"]: r for r in rows if r["receiver"] == "system"}
    added = paced["broker"]["latency_ms_median"] - paced["tcp"]["latency_ms_median"]
    print(f"added latency through the broker at 30 fps (median, into the synthesizer's session): {added:+.2f} ms")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    write_stats_json(args.json, {"rows": rows, "added_latency_ms_median": round(added, 3), "load_average": load})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
