"""The daemon loop behind ``python -m analyzer``: one source, one session, every output.

``Analyzer(AnalyzerConfig(...)).run()`` goes through small steps, each with one job:

1. check the configuration (`AnalyzerConfig.check`: a bad flag fails before anything opens);
2. open the source, then prepare the session before any output exists (`_prepare`: the
   expression model, the session header, the pose points, a fixed neutral face), so a bad
   ``--neutral`` leaves nothing half-written;
3. open the outputs (`_open_outputs`: CSV, recording, progress bar);
4. start the pipeline (`analyzer.pipeline`) and open the session (`_connect`: the TCP client
   or the broker publisher): for a file once its first frame is analysed (the landmarker
   loaded), so the synthesizer's first frame follows its Accept instead of the landmarker's
   start-up, and no frame is lost (a file waits for the Accept); for a live source (a camera,
   ``--realtime``), whose frames are dropped until the Accept, at once;
5. drive the pipeline's results into the outputs (`_drive`);
6. close, in order: the results (the decode thread and the landmarker), the outputs, the
   source; then sum up (`_finish`) into the statistics dict it returns.

After `run`, ``stream_failure`` says why a ``--connect`` session was not streamed (refused,
or nothing reached a synthesizer), or is None.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from analyzer.capture import opencv_on_one_thread
from analyzer.client import BACKOFF_MAX_S, QUEUE_SIZE
from analyzer.errors import ConfigError
from analyzer.fapu import NeutralFace
from analyzer.neutral import GENERIC, SESSION_MODES, resolve_neutral
from analyzer.outputs import CsvSink, Outputs, ProgressBar, RecordingSink, StageStats, median
from analyzer.pipeline import FrameMeasurer, analyze_frames, analyze_stills, load_expression_filter
from analyzer.pose import DEFAULT_POSE_POINTS, control_set
from analyzer.residual import ResidualEncoder
from analyzer.sources import Source, open_source
from protocol.address import parse_host_port
from protocol.errors import LocalProtocolError
from protocol.residual import DEFAULT_LAYOUT, layout_channels
from protocol.stats_json import write_stats_json

log = logging.getLogger(__name__)


@dataclass
class AnalyzerConfig:
    """What ``python -m analyzer`` is asked to do (each field is a CLI flag)."""

    source: str
    connect: str | None = None
    publish: str | None = None  # nats://HOST:PORT: the session through a broker (`analyzer.publisher`)
    record: str | None = None
    csv: str | None = None
    stats_json: str | None = None
    stills: bool = False
    mirror: bool = False  # stills: each photo read as it is and mirrored, averaged (`analyzer.mirror`)
    neutral: str | None = None  # None/"session": learned over the session (stills: generic); "first-frames"; "generic"; a file
    neutral_frames: int = 5
    neutral_from_labels: str | None = None
    neutral_map: str | None = None
    max_frames: int | None = None
    realtime: bool = False
    fps: float | None = None
    width: int | None = None
    height: int | None = None
    session_name: str | None = None
    use_model: bool = True
    residual: bool = False  # frames carry the residual layer (jaw, lids, gaze: protocol.residual)
    pose_points: str = DEFAULT_POSE_POINTS  # "procrustes": the 33 most rigid landmarks, or "paper" (Sec. IV-C's 7)
    quiet: bool = False
    overwrite: bool = True
    queue_size: int = QUEUE_SIZE
    backoff_max_s: float = BACKOFF_MAX_S
    # Wait this long for the synthesizer before the first frame. None: 5 s for files and
    # stills (so a session holds every frame), 0 for live sources (never hold a camera back).
    wait_connect_s: float | None = None
    token_file: str | None = None  # the shared secret sent in the session header (never recorded)
    tls: bool = False  # connect with TLS (implied by tls_ca)
    tls_ca: str | None = None  # trust this CA / self-signed certificate for the synthesizer's
    progress: bool = True
    blendshapes: bool = False  # also ask the landmarker for its 52 blendshape scores, and write them to the CSV
    extra: dict = field(default_factory=dict)

    def check(self) -> None:
        """A `ConfigError` naming the flag for any value that cannot work (nothing is opened yet)."""
        if (self.connect or self.publish or self.record) and not self.use_model:
            raise ConfigError("--connect, --publish and --record send 9-byte frames, which need the expression model "
                              "(drop --no-model)")
        if self.connect and self.publish:
            raise ConfigError("--connect and --publish both send the session: give one of them")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise ConfigError(f"--fps must be a positive number of frames per second, got {self.fps:g}")
        for flag, value in (("--max-frames", self.max_frames), ("--neutral-frames", self.neutral_frames),
                            ("--width", self.width), ("--height", self.height)):
            if value is not None and value < 1:
                raise ConfigError(f"{flag} must be at least 1, got {value}")
        if self.wait_connect_s is not None and not self.wait_connect_s >= 0:
            raise ConfigError(f"--wait-connect must be 0 or more seconds, got {self.wait_connect_s:g}")
        if self.queue_size < 1:
            raise ConfigError(f"the send queue must hold at least 1 frame, got {self.queue_size}")


@dataclass(frozen=True)
class _Session:
    """What the session needs, settled before any output opens."""

    expression_filter: object | None
    header: object | None  # protocol.header.SessionHeader, None under --no-model
    control: object
    weights: object
    neutral: NeutralFace | str | None  # str: a stills neutral resolved per image by the pipeline


@contextlib.contextmanager
def _stop_on_signals(handler):
    """SIGINT/SIGTERM call ``handler`` (a clean stop) while the loop runs; main thread only."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


class Analyzer:
    """The daemon loop: one source, one session, all outputs. `run()` returns the stats dict."""

    def __init__(self, config: AnalyzerConfig):
        self.config = config
        self.stop_event = threading.Event()
        self.client = None
        self.stats_dict: dict | None = None
        self.summary = ""
        self.stream_failure: str | None = None
        self._token: str | None = None
        self._tls = None  # ssl.SSLContext when connecting with TLS
        self._measurer: FrameMeasurer | None = None

    def request_stop(self, *_args) -> None:
        self.stop_event.set()

    def run(self) -> dict:
        cfg = self.config
        cfg.check()
        opencv_on_one_thread()
        endpoint = _endpoint(cfg.connect) or _broker(cfg.publish)
        self._token, self._tls = _credentials(cfg)
        source = open_source(cfg.source, realtime=cfg.realtime, fps=cfg.fps, width=cfg.width, height=cfg.height)
        try:  # whatever fails before the outputs open, the source (a camera, a decoder) is released
            session = self._prepare(source)
        except BaseException:
            source.close()
            raise
        with _stop_on_signals(self.request_stop):
            stats, wall = self._analyse(source, session, endpoint)
        return self._finish(stats, wall)

    def _prepare(self, source: Source) -> _Session:
        cfg = self.config
        if cfg.stills and not source.still:
            raise ConfigError(f"--stills needs an image or a folder of images, got {cfg.source}")
        if cfg.mirror and not cfg.stills:
            raise ConfigError("--mirror reads each still twice: it needs --stills (video frames are read once)")
        filt, fingerprint = load_expression_filter() if cfg.use_model else (None, None)
        header = None if fingerprint is None else _session_header(cfg, source, fingerprint)
        control, weights = control_set(cfg.pose_points)
        # A lone image has no "first frames" to be neutral: it gets the generic face.
        lone_still = source.still and source.frame_count == 1
        neutral = cfg.neutral or (GENERIC if cfg.stills or lone_still else None)
        if neutral in SESSION_MODES and (cfg.stills or lone_still):
            raise ConfigError(f"--neutral {neutral} learns the neutral from a video; for photos use generic, "
                              "a neutral photo, --neutral-from-labels or --neutral-map")
        if neutral is not None and neutral not in SESSION_MODES and not (
                cfg.stills and (cfg.neutral_from_labels or cfg.neutral_map)):
            neutral = resolve_neutral(neutral, cfg.neutral_frames, mirror=cfg.stills and cfg.mirror,
                                      control=control, weights=weights)
        return _Session(filt, header, control, weights, neutral)

    def _analyse(self, source: Source, session: _Session, endpoint) -> tuple[StageStats, float]:
        outputs = Outputs()
        results = None
        try:
            self._open_outputs(outputs, source, session)
            results = self._results(source, session)
            # A live source's frames are not held for the session: it opens at once, to be there for
            # the first one.  A file's wait for the session (`_connect`), after its first frame.
            if endpoint and source.live:
                self._connect(outputs, source, session, endpoint)
            t0 = time.perf_counter()
            first = next(results, None)  # the landmarker is loaded and has tracked a frame
            started_s = time.perf_counter() - t0
            if endpoint and not source.live:
                self._connect(outputs, source, session, endpoint)
            return _drive(itertools.chain([first] if first is not None else [], results), outputs, started_s)
        finally:
            if results is not None:
                # Ends the decode thread and the landmarker now, not at garbage collection:
                # an error mid-loop must not release the source under a thread still reading it.
                results.close()
            try:
                outputs.close()
            finally:
                source.close()

    def _open_outputs(self, outputs: Outputs, source: Source, session: _Session) -> None:
        cfg = self.config
        if cfg.csv:
            outputs.rows.append(CsvSink(cfg.csv, stills=source.still and cfg.stills, blendshapes=cfg.blendshapes))
        if cfg.record:
            outputs.wire.append(RecordingSink(cfg.record, session.header, overwrite=cfg.overwrite))
        if cfg.progress and not cfg.quiet and not source.live:
            total = source.frame_count
            if cfg.max_frames is not None and total is not None:
                total = min(total, cfg.max_frames)
            outputs.rows.append(ProgressBar(total, Path(str(source.name)).name))

    def _connect(self, outputs: Outputs, source: Source, session: _Session, endpoint) -> None:
        """Start the session's network sink; for a file, wait (``--wait-connect``) for its Accept, so the
        session holds every frame."""
        cfg = self.config
        self.client = self._client(endpoint, session).start()
        outputs.wire.append(self.client)
        wait = cfg.wait_connect_s if cfg.wait_connect_s is not None else (0.0 if source.live else 5.0)
        if wait > 0 and not self.client.wait_streaming(wait) and self.client.fatal is None:
            log.warning("no synthesizer at %s after %.1f s; analysing anyway", cfg.connect or endpoint, wait)

    def _client(self, endpoint, session: _Session):
        """The session's network sink: a TCP client (`--connect`) or a broker publisher (`--publish`)."""
        cfg = self.config
        if isinstance(endpoint, tuple):
            from dataclasses import replace

            from analyzer.client import StreamClient

            # The token goes on the wire only: the recording above holds the header without it.
            wire_header = replace(session.header, token=self._token).encode()
            return StreamClient(*endpoint, wire_header, queue_size=cfg.queue_size,
                                backoff_max_s=cfg.backoff_max_s, tls=self._tls)
        from analyzer.publisher import BrokerPublisher

        # Through a broker the token is the broker's credential, never in the header.
        return BrokerPublisher(endpoint, session.header, token=self._token, tls=self._tls,
                               queue_size=cfg.queue_size, backoff_max_s=cfg.backoff_max_s)

    def _results(self, source: Source, session: _Session):
        cfg = self.config
        encoder = None
        if cfg.residual and session.expression_filter is not None:
            from protocol.model import FapSynthesizer
            encoder = ResidualEncoder(FapSynthesizer(session.expression_filter.model), DEFAULT_LAYOUT)
        measurer = self._measurer = FrameMeasurer(session.expression_filter, control=session.control,
                                                  weights=session.weights, residual=encoder)
        if cfg.stills:
            return analyze_stills(source, neutral=session.neutral, neutral_from_labels=cfg.neutral_from_labels,
                                  neutral_map=cfg.neutral_map, max_frames=cfg.max_frames, stop=self.stop_event,
                                  measurer=measurer, mirror=cfg.mirror)
        return analyze_frames(source, neutral=session.neutral, neutral_frames=cfg.neutral_frames,
                              max_frames=cfg.max_frames, stop=self.stop_event, measurer=measurer,
                              blendshapes=cfg.blendshapes)

    def _finish(self, stats: StageStats, wall: float) -> dict:
        extra = {"wall_s": round(wall, 3), "dropped_capture": stats.dropped_capture,
                 "interrupted": self.stop_event.is_set()}
        self.summary = stats.summary_line(extra)
        if self._measurer is not None:  # what the FAPs were measured against (after the summary line)
            extra["neutral"] = self._measurer.neutral_report()
        if self.client is not None:
            cs = self.client.stats
            extra["network"] = {"sent": cs.sent, "dropped": cs.dropped, "dropped_offline": cs.dropped_offline,
                                "connections": cs.connections, "rejects": cs.rejects,
                                "latency_ms": median(cs.latencies_ms)}
            if self.client.fatal:
                extra["network"]["fatal"] = self.client.fatal
            if getattr(self.client, "session_ids", None) is not None:  # through a broker: each session's id
                extra["network"]["session_ids"] = list(self.client.session_ids)
            self.stream_failure = self.client.failure()
            self.summary += f" sent={cs.sent} net_dropped={cs.dropped}"
        self.stats_dict = stats.as_dict(extra)
        if self.config.stats_json:
            write_stats_json(self.config.stats_json, self.stats_dict)
        return self.stats_dict


def _endpoint(connect: str | None) -> tuple[str, int] | None:
    if not connect:
        return None
    try:
        return parse_host_port(connect)
    except ValueError as exc:
        raise ConfigError(f"--connect: {exc}") from None


def _broker(publish: str | None):
    if not publish:
        return None
    from protocol.broker import parse_broker_url
    try:
        return parse_broker_url(publish)
    except ValueError as exc:
        raise ConfigError(f"--publish: {exc}") from None


def _credentials(cfg: AnalyzerConfig):
    """(token or None, TLS context or None) from --token-file and --tls/--tls-ca; a file that
    cannot be used is a `ConfigError` now, before anything opens."""
    from protocol.credentials import CredentialsError, load_token

    try:
        token = load_token(cfg.token_file) if cfg.token_file else None
        tls = None
        if cfg.tls or cfg.tls_ca:
            from protocol.tls import client_context
            tls = client_context(cfg.tls_ca)
    except CredentialsError as exc:
        raise ConfigError(str(exc)) from None
    return token, tls


def _session_header(cfg: AnalyzerConfig, source: Source, fingerprint: bytes):
    from protocol.header import SessionHeader

    fields = dict(fps=source.fps, model_fingerprint=fingerprint, session_name=cfg.session_name or Path(str(source.name)).stem,
                  source=str(source.name)[:200], frame_size=tuple(source.size))
    try:
        if cfg.residual:
            return SessionHeader.with_residual(DEFAULT_LAYOUT, len(layout_channels(DEFAULT_LAYOUT)), **fields)
        return SessionHeader(**fields)
    except LocalProtocolError as exc:  # e.g. an --fps the header cannot carry
        raise ConfigError(f"session header: {exc}") from None


def _drive(results, outputs: Outputs, started_s: float = 0.0) -> tuple[StageStats, float]:
    """Every result into the outputs; the statistics and the loop's wall time, plus ``started_s``
    (the pipeline's start before the loop: the landmarker's loading counts, the wait for the
    synthesizer does not)."""
    stats = StageStats()
    t_start = time.perf_counter() - started_s
    for r in results:
        t0 = time.perf_counter()
        done = outputs.write(r)
        stats.add(r, done, output_ms=(done - t0) * 1000.0)
    return stats, time.perf_counter() - t_start
