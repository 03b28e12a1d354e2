"""``python -m synthesizer serve | replay | inspect | export-gltf`` (see ``--help`` of each)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import signal
import sys
from pathlib import Path

from protocol.address import parse_host_port
from protocol.environment import env_default
from protocol.stats_json import write_stats_json

from . import defaults, event_loop
from .stall import STALL_FRACTION, STALL_WINDOW

log = logging.getLogger("synthesizer")

# Environment defaults for `serve` (a flag always wins): how docker-compose.yml configures it.
ENVIRONMENT = {
    "NINEBYTE_LISTEN": "--listen", "NINEBYTE_OUT": "--out", "NINEBYTE_PREVIEW": "--preview",
    "NINEBYTE_SIZE": "--size", "NINEBYTE_IDLE_TIMEOUT": "--idle-timeout", "NINEBYTE_WEB": "--web",
    "NINEBYTE_VMC": "--vmc",
    "NINEBYTE_TOKEN_FILE": "--token-file", "NINEBYTE_TLS_CERT": "--tls-cert", "NINEBYTE_TLS_KEY": "--tls-key",
    "NINEBYTE_NATS": "--nats", "NINEBYTE_NATS_TOKEN_FILE": "--nats-token-file", "NINEBYTE_NATS_TLS_CA": "--nats-tls-ca",
    "NINEBYTE_EVENT_LOOP": "--event-loop",
}


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
        if w <= 0 or h <= 0 or w > 8192 or h > 8192 or w % 2 or h % 2:
            raise ValueError
        return w, h
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like {defaults.SIZE} (even sides: H.264 needs them), "
                                         f"got {text!r}") from None


def _host_port(flag: str, any_port: bool = True):
    """A HOST:PORT (`protocol.address.parse_host_port`), refused naming its flag: one to listen on
    (port 0: any free one), or with ``any_port=False`` one to send to (1..65535)."""
    def parse(text: str) -> tuple[str, int]:
        try:
            return parse_host_port(text, any_port=any_port)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be HOST:PORT, got {text!r}") from None
    return parse


def _event_loop(text: str) -> str:
    """An event loop `synthesizer.event_loop` can make here (checked as a flag's value, an environment's too)."""
    try:
        event_loop.loop_factory(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    except ImportError:
        raise argparse.ArgumentTypeError(f"{text} is not installed here") from None
    return text


def _seconds(text: str) -> float:
    """A timeout: a finite number of seconds above zero (0 or less would end every session at once)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number of seconds above 0, got {text!r}")
    return value


def _at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number, at least 1, got {text!r}")
    return value


def _seconds_or_never(text: str) -> float:
    """A window in seconds, or 0 for none."""
    return 0.0 if text.strip() in ("0", "0.0") else _seconds(text)


def _write_stats(path: str | None, stats: dict) -> None:
    if path:
        write_stats_json(path, stats)


def _print_summary(kind: str, stats: dict) -> None:
    stage = ", ".join(f"{k} {v:.3f}" for k, v in stats["stage_ms"].items())
    print(f"{kind}: {stats['frames']} frames, {stats['fps']:.1f} fps rendering; ms/frame: {stage}")


def _broker_url(text: str):
    from protocol.broker import parse_broker_url
    try:
        return parse_broker_url(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _broker_credentials(args):
    """(token, TLS context) for the broker connection, or the exit status after one line."""
    from protocol.credentials import CredentialsError, load_token
    from protocol.tls import client_context
    try:
        token = load_token(args.nats_token_file) if args.nats_token_file else None
        tls = client_context(args.nats_tls_ca, flag="--nats-tls-ca") if args.nats_tls_ca else None
    except CredentialsError as exc:
        print(f"synthesizer serve --nats: {exc}", file=sys.stderr)
        return 2
    return token, tls


async def _start_broker(server, args, credentials):
    """Take sessions from the broker (`synthesizer.broker`): the intake, or the fatal reason in one line."""
    import os
    import socket

    from .broker import BrokerIntake, BrokerRefused, LiveDirectory
    token, tls = credentials
    name = f"{socket.gethostname()}:{os.getpid()}"
    intake = BrokerIntake(server, args.nats, token=token, tls=tls, name=f"ninebyte synthesizer {name}")
    live = LiveDirectory(intake, renderer=name)
    server.events.add(live)
    try:
        await intake.start()
    except BrokerRefused as exc:
        return f"synthesizer serve --nats: {exc}"
    intake.spawn(live.start())
    return intake


async def _start_server(args):
    """The started server, or the exit status after one line on stderr (bad credentials, a refused
    open door, a taken port, an output folder that cannot be made, the viewer's files missing)."""
    from protocol.credentials import CredentialsError

    from .access import Access, OpenDoorRefused
    from .server import SynthesizerServer
    from .web.files import WebAssetsMissing
    # With --nats the TCP listener is there only when asked for (two synthesizers on one host).
    host, port = args.listen or ((None, None) if args.nats else (defaults.HOST, defaults.PORT))
    try:
        access = Access.from_files(args.token_file, args.tls_cert, args.tls_key)
    except CredentialsError as exc:
        print(f"synthesizer serve: {exc}", file=sys.stderr)
        return 2
    preview_host, preview_port = args.preview or (None, None)
    server = SynthesizerServer(args.out, host, port, width=args.size[0], height=args.size[1],
                               antialias=args.antialias, idle_timeout=args.idle_timeout,
                               handshake_timeout=args.handshake_timeout, frames_dir=args.frames,
                               preview_port=preview_port, preview_host=preview_host, max_sessions=args.max_sessions,
                               workers=args.workers, web=args.web, arkit_csv=args.arkit_csv, vmc=args.vmc,
                               render_workers=args.render_workers, stall_window=args.stall_window, access=access)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"cannot create the output folder {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    try:
        await server.start()
    except OSError as exc:
        print(f"cannot listen on {host}:{port}: {exc.strerror or exc}", file=sys.stderr)
        await server.close()
        return 2
    except (WebAssetsMissing, OpenDoorRefused) as exc:
        flag = " --web" if isinstance(exc, WebAssetsMissing) else ""
        print(f"synthesizer serve{flag}: {exc}", file=sys.stderr)
        return 2
    return server


def _serving_line(server, args, intake) -> str:
    http = "https" if server.access.tls else "http"
    ways = ([f"listening on {server.host}:{server.port}{' (TLS)' if server.access.tls else ''}"]
            if server.port is not None else []) + ([f"taking sessions from the broker at {args.nats}"] if intake else [])
    return (f"synthesizer {' and '.join(ways)}, writing to {args.out}"
            + (f"; preview at {http}://{server.preview.host}:{server.preview_port}/" if server.preview_port else "")
            + (f"; browser viewer at {http}://{args.web[0]}:{server.web_port}/" if server.web_port else ""))


async def _serve(args) -> int:
    credentials = _broker_credentials(args) if args.nats else None
    if isinstance(credentials, int):
        return credentials
    server = await _start_server(args)
    if isinstance(server, int):
        return server
    intake = await _start_broker(server, args, credentials) if args.nats else None
    if isinstance(intake, str):
        await server.close()
        print(intake, file=sys.stderr)
        return 2
    print(_serving_line(server, args, intake), flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await stop.wait()
    print("shutting down ...", flush=True)
    if intake is not None:
        await intake.stop_taking()  # no new session from the broker while the others finish
    await server.close()
    if intake is not None:
        await intake.close()
        if intake.lost_frames:
            print(f"  {intake.lost_frames} frames lost between the broker and the renderers (behind, or dropped)")
    stats = server.stats()
    for s in stats["sessions"]:
        print(f"  {s['session']}: {s['frames']} frames, {s['reason']}")
    _print_summary("serve", stats)
    _write_stats(args.stats_json, stats)
    return 0


def _broker_flags(serve) -> None:
    b = serve.add_argument_group("through a NATS broker (synthesizer.broker)")
    b.add_argument("--nats", type=_broker_url, default=env_default("NINEBYTE_NATS"), metavar="nats://HOST:PORT",
                   help="also take sessions from a NATS broker (tls://HOST:PORT for TLS): the synthesizers of "
                        "the broker's queue group share them, each rendered by one")
    b.add_argument("--nats-token-file", metavar="FILE", default=env_default("NINEBYTE_NATS_TOKEN_FILE"),
                   help="the broker's token (nats-server's authorization { token }), from a file")
    b.add_argument("--nats-tls-ca", metavar="FILE", default=env_default("NINEBYTE_NATS_TLS_CA"),
                   help="trust this CA or self-signed certificate for the broker's TLS (implies TLS)")


def _serve_parser(sub, common) -> None:
    s = sub.add_parser("serve", help="accept sessions over TCP, render each to DIR/<session>.mp4 + .faps.csv",
                       epilog="environment variables (defaults for the flags): "
                              + ", ".join(f"{k} ({v})" for k, v in ENVIRONMENT.items()))
    # argparse passes string defaults through `type`, so the environment's text is checked like a flag's.
    s.add_argument("--listen", type=_host_port("--listen"), default=env_default("NINEBYTE_LISTEN"),
                   help=f"HOST:PORT (default {defaults.HOST}:{defaults.PORT}; with --nats: no TCP listener unless given)")
    s.add_argument("--out", type=Path, required=env_default("NINEBYTE_OUT") is None, default=env_default("NINEBYTE_OUT"),
                   help="output folder")
    s.add_argument("--idle-timeout", type=_seconds, default=env_default("NINEBYTE_IDLE_TIMEOUT", defaults.IDLE_TIMEOUT_S),
                   help="seconds without bytes before a session ends")
    s.add_argument("--handshake-timeout", type=_seconds, default=defaults.HANDSHAKE_TIMEOUT_S,
                   help="seconds to send the session header")
    s.add_argument("--max-sessions", type=_at_least_one, default=defaults.MAX_SESSIONS,
                   help=f"sessions rendered at once (default {defaults.MAX_SESSIONS}; handshakes in progress "
                        "do not count)")
    s.add_argument("--stall-window", type=_seconds_or_never, default=STALL_WINDOW, metavar="SECONDS",
                   help=f"a session whose peer sends under {STALL_FRACTION * 100:g}%% of its declared frame rate "
                        f"this long ends as stalled (default {STALL_WINDOW:g}; 0: never)")
    s.add_argument("--preview", type=_host_port("--preview"), default=env_default("NINEBYTE_PREVIEW"),
                   metavar="[HOST:]PORT", help="serve a live preview page on PORT (host 127.0.0.1 unless given; "
                                               "beyond loopback it asks for the token)")
    s.add_argument("--web", type=_host_port("--web"), default=env_default("NINEBYTE_WEB"), metavar="HOST:PORT",
                   help="serve the browser viewer (a page that rebuilds each live session's face from its bytes)")
    s.add_argument("--vmc", type=_host_port("--vmc", any_port=False), default=env_default("NINEBYTE_VMC"), metavar="HOST:PORT",
                   help="send each live frame's blendshapes and head to a VMC receiver over OSC "
                        f"(VSeeFace: port {defaults.VMC_PORT})")
    s.add_argument("--arkit-csv", action="store_true",
                   help="also write DIR/<session>.arkit.csv: ARKit blendshape weights per frame (Live Link Face's CSV)")
    sec = s.add_argument_group("access (beyond loopback a token is required)")
    sec.add_argument("--token-file", metavar="FILE", default=env_default("NINEBYTE_TOKEN_FILE"),
                     help="require this shared secret in every session header (and on the preview/viewer "
                          "beyond loopback)")
    sec.add_argument("--tls-cert", metavar="FILE", default=env_default("NINEBYTE_TLS_CERT"),
                     help="serve TLS with this certificate chain (PEM)")
    sec.add_argument("--tls-key", metavar="FILE", default=env_default("NINEBYTE_TLS_KEY"),
                     help="the certificate's private key (PEM; default: in --tls-cert)")
    _broker_flags(s)
    s.add_argument("--workers", choices=("process", "thread"), default="process",
                   help="render in worker processes (default; they run in parallel) or threads of the server")
    s.add_argument("--render-workers", type=_at_least_one, default=None, metavar="N",
                   help="render workers, started with the server, each serving many sessions "
                        "(default: one per core for processes, 1 for threads)")
    s.add_argument("--event-loop", type=_event_loop, metavar="{" + ",".join(event_loop.LOOPS) + "}",
                   default=env_default("NINEBYTE_EVENT_LOOP"),  # None: `event_loop.default_loop`, as serve starts
                   help="the server's event loop (default: uvloop where it is installed, else asyncio's own)")
    common(s)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m synthesizer", description="ninebyte synthesizer")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p):
        p.add_argument("--size", type=_size, default=env_default("NINEBYTE_SIZE", defaults.SIZE),
                       help=f"output WxH (default {defaults.SIZE})")
        p.add_argument("--antialias", choices=("fxaa", "msaa", "none"), default=defaults.ANTIALIAS)
        p.add_argument("--frames", type=Path, default=None, help="also write PNG frames under this folder")
        p.add_argument("--stats-json", default=None, help="write frames/fps/stage_ms to this JSON file")

    _serve_parser(sub, common)

    r = sub.add_parser("replay", help="render a recording to an MP4")
    r.add_argument("recording", type=Path)
    r.add_argument("--out", type=Path, required=True, help="the MP4 to write")
    r.add_argument("--realtime", action="store_true", help="pace at the recording's frame rate")
    r.add_argument("--csv", type=Path, default=None, help="also write the reconstructed FAPs")
    r.add_argument("--arkit-csv", type=Path, default=None,
                   help="also write ARKit blendshape weights per frame, in Live Link Face's CSV layout")
    common(r)

    i = sub.add_parser("inspect", help="pictures of the face model for people to look at")
    i.add_argument("--out", type=Path, required=True, help="output folder")

    g = sub.add_parser("export-gltf", help="the avatar as binary glTF 2.0 (one morph target per FAP table piece)")
    g.add_argument("out", type=Path, help="the .glb to write")

    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from protocol.asset_dir import AssetError
    from protocol.model import ModelError

    from protocol.canonical_face import MeshFormatError
    from .session_outputs import SinkError
    try:
        return _run(args)
    except (AssetError, ModelError, MeshFormatError, SinkError, OSError) as exc:
        # one line for what the user can fix (missing assets, unwritable folders, ...)
        detail = f"{exc.strerror}: {exc.filename}" if isinstance(exc, OSError) and exc.strerror else str(exc)
        print(f"synthesizer {args.command}: {detail}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


def _run(args) -> int:
    if args.command == "serve":
        return event_loop.run(_serve(args), args.event_loop)
    if args.command == "replay":
        from .replay import ReplayError, render_recording
        try:
            stats = render_recording(args.recording, args.out, width=args.size[0], height=args.size[1],
                                     realtime=args.realtime, frames_dir=args.frames, csv_path=args.csv,
                                     arkit_csv=args.arkit_csv,
                                     antialias=args.antialias)
        except ReplayError as exc:
            print(f"replay failed: {exc}", file=sys.stderr)
            return 1
        _print_summary(f"replay {args.recording} -> {args.out}", stats)
        if stats["truncated_bytes"]:
            print(f"  {stats['truncated_bytes']} trailing bytes of an incomplete frame ignored")
        if stats["error"]:  # bad bytes in the recording, or an output that could not be written
            print(f"synthesizer replay: {stats['error']} (the video holds the frames before)", file=sys.stderr)
        _write_stats(args.stats_json, stats)
        return 0 if not stats["error"] else 1
    if args.command == "inspect":
        from .pictures import write_pictures
        try:
            import pyvista  # noqa: F401 (the mesh picture; an extra that the runtime install leaves out)
        except ImportError:
            print("synthesizer inspect: needs pyvista: pip install 'ninebyte[inspect]'", file=sys.stderr)
            return 1
        for path in write_pictures(args.out):
            print(f"wrote {path}")
        return 0
    if args.command == "export-gltf":
        return _export_gltf(args.out)
    return 2


def _export_gltf(out: Path) -> int:
    from .gltf_export import default_glb
    data = default_glb()
    part = out.with_name(out.name + ".part")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        part.write_bytes(data)
        part.replace(out)  # never a half-written file under the real name
    except OSError as exc:
        with contextlib.suppress(OSError):
            part.unlink()
        print(f"synthesizer export-gltf: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"wrote {out} ({len(data)} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
