"""Command line of the analyzer daemon: ``python -m analyzer SOURCE [outputs]``.

Errors the user can fix (bad source, bad flag, missing neutral) print one line to stderr
and exit non-zero; no traceback (the exit statuses are listed in `analyzer.errors`).  The
summary line goes to stdout at the end (also after SIGINT/SIGTERM, which stop the loop
cleanly and close the recording, and when a --connect session was refused).
"""

from __future__ import annotations

import argparse
import logging
import sys

from analyzer.errors import AnalyzerError, StreamError
from analyzer.pose import DEFAULT_POSE_POINTS, POSE_POINT_SETS
from protocol.environment import env_default

# Environment variables that give flags their defaults (the flag wins).
ENVIRONMENT = {
    "NINEBYTE_SOURCE": "source",
    "NINEBYTE_CONNECT": "connect",
    "NINEBYTE_PUBLISH": "publish",
    "NINEBYTE_RECORD": "record",
    "NINEBYTE_CSV": "csv",
    "NINEBYTE_STATS_JSON": "stats_json",
    "NINEBYTE_NEUTRAL": "neutral",
    "NINEBYTE_SESSION_NAME": "session_name",
    "NINEBYTE_LOG_LEVEL": "log_level",
    "NINEBYTE_TOKEN_FILE": "token_file",
    "NINEBYTE_TLS_CA": "tls_ca",
    "NINEBYTE_RESIDUAL": "residual",
}


def build_parser() -> argparse.ArgumentParser:
    env_help = "\n".join(f"  {k:<22} default for --{v.replace('_', '-')}" if v != "source" else f"  {k:<22} default SOURCE"
                         for k, v in ENVIRONMENT.items())
    p = argparse.ArgumentParser(
        prog="python -m analyzer",
        description="Video in, 9-byte frames out: MediaPipe landmarks -> MPEG-4 FAPs and head pose "
                    "(Zhang et al. 2008, Sec. IV) -> DBN -> six expression probabilities.",
        epilog="environment variables:\n" + env_help,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("source", nargs="?", default=env_default("NINEBYTE_SOURCE"),
                   help="/dev/videoN or a camera index, a video file, an image, or a folder of images")
    for add_group in (_output_flags, _security_flags, _source_flags, _neutral_flags, _misc_flags):
        add_group(p)
    return p


def _output_flags(p: argparse.ArgumentParser) -> None:
    out = p.add_argument_group("outputs")
    out.add_argument("--connect", metavar="HOST:PORT", default=env_default("NINEBYTE_CONNECT"),
                     help="stream the session to a synthesizer (reconnects with backoff)")
    out.add_argument("--publish", metavar="nats://HOST:PORT", default=env_default("NINEBYTE_PUBLISH"),
                     help="publish the session through a NATS broker (tls://HOST:PORT for TLS), to whichever "
                          "synthesizer of the broker's queue group takes it; a lost broker or synthesizer starts a "
                          "fresh session (the token file is the broker's token)")
    out.add_argument("--wait-connect", type=float, default=None, metavar="SECONDS",
                     help="with --connect or --publish: wait up to SECONDS for the synthesizer before the first frame "
                          "(default: 5 for files and stills, 0 for live sources)")
    out.add_argument("--record", metavar="FILE", default=env_default("NINEBYTE_RECORD"),
                     help="write the same bytes to a recording (.nb), flushed per frame")
    out.add_argument("--csv", metavar="FILE", default=env_default("NINEBYTE_CSV"), help="one row per frame")
    out.add_argument("--blendshapes", action="store_true",
                     help="also write the landmarker's 52 blendshape scores to the CSV (bs_<name> columns, 0..1)")
    out.add_argument("--stats-json", metavar="FILE", default=env_default("NINEBYTE_STATS_JSON"),
                     help="frames, frames_with_face, fps, stage_ms as JSON")


def _security_flags(p: argparse.ArgumentParser) -> None:
    sec = p.add_argument_group("security (--connect, --publish)")
    sec.add_argument("--token-file", metavar="FILE", default=env_default("NINEBYTE_TOKEN_FILE"),
                     help="the synthesizer's shared secret, sent in the session header (never in the recording)")
    sec.add_argument("--tls", action="store_true", help="connect with TLS, checking the synthesizer's certificate")
    sec.add_argument("--tls-ca", metavar="FILE", default=env_default("NINEBYTE_TLS_CA"),
                     help="trust this CA or self-signed certificate for the synthesizer (implies --tls)")


def _source_flags(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("source")
    src.add_argument("--realtime", action="store_true", help="pace a file at its frame rate (drop when behind)")
    src.add_argument("--fps", type=float, help="frame rate override (files: media time; cameras: requested)")
    src.add_argument("--width", type=int, help="requested camera width")
    src.add_argument("--height", type=int, help="requested camera height")
    src.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")
    src.add_argument("--stills", action="store_true",
                     help="each image of a folder is its own session (DBN from its prior); CSV gets a source column")
    src.add_argument("--mirror", action="store_true",
                     help="stills: read each photo (and calm photo) twice, as it is and mirrored, and average the two "
                          "readings (twice the landmarker's time; the model was learned without it: lab/model/README.md)")


def _neutral_flags(p: argparse.ArgumentParser) -> None:
    neu = p.add_argument_group("neutral face (FAPUs and FAP zero points)")
    neu.add_argument("--neutral", metavar="session|first-frames|generic|IMAGE_OR_VIDEO",
                     default=env_default("NINEBYTE_NEUTRAL"),
                     help="session (default for videos and cameras): the first --neutral-frames faces are the "
                          "reference and the calm face is learned as the session goes; first-frames: those faces, "
                          "fixed; generic: the average face (default for stills and a lone image); or a neutral "
                          "photo/video of the person. The CSV's neutral column and the stats say which was used")
    neu.add_argument("--neutral-frames", type=int, default=5, metavar="N",
                     help="reference / first-frames neutral = median of N faces (default 5)")
    neu.add_argument("--neutral-from-labels", metavar="TSV",
                     help="stills: pair each photo with its performer's neutral photos (columns path, performer, posed_label)")
    neu.add_argument("--neutral-map", metavar="TSV", help="stills: explicit pairs (columns source, neutral)")


def _misc_flags(p: argparse.ArgumentParser) -> None:
    misc = p.add_argument_group("misc")
    misc.add_argument("--session-name", default=env_default("NINEBYTE_SESSION_NAME"), help="name sent in the session header")
    misc.add_argument("--pose-points", choices=POSE_POINT_SETS, default=DEFAULT_POSE_POINTS,
                      help="pose control points: procrustes, the landmarker's 33 most rigid landmarks (1.9 deg pitch "
                           "error on video_dev vs 5.0), or paper, Sec. IV-C's 7 (eye corners, nose); "
                           f"default {DEFAULT_POSE_POINTS}")
    misc.add_argument("--residual", action=argparse.BooleanOptionalAction,
                      default=env_default("NINEBYTE_RESIDUAL", "0").lower() not in ("0", "no", "off", "false"),
                      help="send the residual layer: 16-byte frames that add the jaw, both upper eyelids, the gaze and "
                           "two learned components to the 9 bytes, so the avatar talks, blinks and looks "
                           "(default: off, NINEBYTE_RESIDUAL=1 turns it on; a synthesizer from before the layer "
                           "refuses such a session)")
    misc.add_argument("--no-model", action="store_true",
                      help="skip the DBN: FAPs and pose only (no probabilities, no 9-byte frames)")
    misc.add_argument("--no-overwrite", action="store_true", help="refuse to replace an existing recording")
    misc.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")
    misc.add_argument("--log-level", default=env_default("NINEBYTE_LOG_LEVEL", "INFO"),
                      choices=["DEBUG", "INFO", "WARNING", "ERROR"])


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.log_level.upper() not in ("DEBUG", "INFO", "WARNING", "ERROR"):  # a bad NINEBYTE_LOG_LEVEL
        parser.error(f"log level must be DEBUG, INFO, WARNING or ERROR, got {args.log_level!r}")
    args.log_level = args.log_level.upper()
    logging.basicConfig(level="WARNING" if args.quiet else args.log_level,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.log_level != "DEBUG":
        from analyzer.sources import quiet_native_video_logs

        quiet_native_video_logs()
    if not args.source:
        parser.error("no SOURCE given (argument or NINEBYTE_SOURCE)")
    from analyzer.daemon import Analyzer, AnalyzerConfig

    config = AnalyzerConfig(
        source=args.source, connect=args.connect, publish=args.publish, record=args.record, csv=args.csv, stats_json=args.stats_json,
        stills=args.stills, mirror=args.mirror, neutral=args.neutral, neutral_frames=args.neutral_frames,
        neutral_from_labels=args.neutral_from_labels, neutral_map=args.neutral_map, max_frames=args.max_frames,
        realtime=args.realtime, fps=args.fps, width=args.width, height=args.height,
        session_name=args.session_name, use_model=not args.no_model, residual=args.residual, pose_points=args.pose_points, quiet=args.quiet,
        overwrite=not args.no_overwrite, wait_connect_s=args.wait_connect,
        token_file=args.token_file, tls=args.tls, tls_ca=args.tls_ca, blendshapes=args.blendshapes,
    )
    analyzer = Analyzer(config)
    try:
        analyzer.run()
    except AnalyzerError as exc:
        print(f"analyzer: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except FileExistsError as exc:
        print(f"analyzer: error: {exc.filename}: already exists (drop --no-overwrite)", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"analyzer: error: {exc}", file=sys.stderr)
        return 1
    print(analyzer.summary)
    if analyzer.stream_failure is not None:
        print(f"analyzer: error: {analyzer.stream_failure}", file=sys.stderr)
        return StreamError.exit_code
    return 0  # also after SIGINT/SIGTERM: the shutdown was clean and the outputs are complete


if __name__ == "__main__":
    sys.exit(main())
