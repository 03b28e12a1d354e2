"""The analyzer as a library: frames in, per-frame results (and 9-byte frames) out.

Two entry points, neither needing a subprocess:

* ``analyze_frames(source, ...)`` / ``analyze_stills(source, ...)``: iterators of
  `FrameResult` (index, timestamp, success, pose angles, FAP dict, probabilities, frame bytes).
* ``Analyzer(AnalyzerConfig(...)).run()``: the daemon loop behind ``python -m analyzer``:
  it feeds the outputs (TCP client, recording, CSV) and returns the statistics dict.

Stages per frame: decode (its own thread, `analyzer.sources`) -> track (`analyzer.tracker`)
-> pose + Eq. 4 (`analyzer.pose`) -> FAPs (`analyzer.faps`) -> DBN
(`protocol.model.ExpressionFilter`) -> encode (`protocol.frame.encode_frame`) -> send.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analyzer.errors import ConfigError
from analyzer.fapu import NeutralFace
from analyzer.faps import FapExtractor, ReliabilityLimits
from analyzer.neutral import GENERIC, LabelledNeutrals, NeutralCollector, NeutralMap, resolve_neutral
from analyzer.pose import CONTROL_LANDMARKS, Pose, control_set, face_frame_points
from analyzer.sources import Frame, Source, open_source, threaded_frames
from analyzer.tracker import Detection, FaceTracker
from protocol.errors import LocalProtocolError
from protocol.frame import encode_frame

log = logging.getLogger(__name__)

# Confidence from the pose fit: the control points' RMS reprojection error (model units, cm)
# mapped to (0, 1]; 0.25 cm of misfit (a quarter of the eye's height) halves it.
_CONFIDENCE_HALF_CM = 0.25


@dataclass(frozen=True)
class FrameResult:
    """One analysed frame.

    pose_angles: (yaw, pitch, roll) degrees (`protocol.pose_convention`), None without a face.
    faps: {measure key: FAPU value or None (missing)}, None without a face or neutral.
    probabilities: (6,) in `protocol.vocabulary.EXPRESSIONS` order, None without a model.
    frame_bytes: the 9 wire bytes, None without a model.
    timings: stage -> milliseconds for this frame.
    """

    index: int
    timestamp_s: float
    captured: float
    success: bool
    confidence: float
    pose_angles: tuple[float, float, float] | None
    faps: dict[str, float | None] | None
    probabilities: np.ndarray | None
    frame_bytes: bytes | None
    timings: dict[str, float]
    name: str = ""
    detection: Detection | None = None
    pose: Pose | None = None


def load_expression_filter():
    """(filter, fingerprint) from the project's coupled expression model."""
    try:
        from protocol.model import ExpressionFilter, load_default_model
    except ImportError as exc:
        raise ConfigError(f"expression model unavailable ({exc}); use --no-model to output FAPs only") from None
    model = load_default_model()
    fingerprint = model.fingerprint
    if callable(fingerprint):
        fingerprint = fingerprint()
    return ExpressionFilter(model), bytes(fingerprint)


class FrameMeasurer:
    """Pose, FAPs, DBN and encoding for one session (the stateful per-frame core)."""

    def __init__(self, expression_filter=None, limits: ReliabilityLimits = ReliabilityLimits(),
                 control: np.ndarray = CONTROL_LANDMARKS, weights: np.ndarray | None = None):
        self.filter = expression_filter
        self.limits = limits
        self.control = control
        self.weights = weights
        self._extractors: dict[int, FapExtractor] = {}
        # The neutral face must be calibrated with the same control points as the frames.
        self.pose_points = {"control": control, "weights": weights}
        self._last_angles = (0.0, 0.0, 0.0)

    def extractor(self, neutral: NeutralFace) -> FapExtractor:
        key = id(neutral)
        ex = self._extractors.get(key)
        if ex is None or ex.neutral is not neutral:
            ex = self._extractors[key] = FapExtractor(neutral, self.limits)
        return ex

    def reset(self) -> None:
        if self.filter is not None:
            self.filter.reset()
        self._last_angles = (0.0, 0.0, 0.0)

    def measure(self, frame: Frame, det: Detection | None, neutral: NeutralFace | None,
                track_ms: float) -> FrameResult:
        timings = {"decode": frame.decode_ms, "track": track_ms}
        pose = faps = None
        confidence = 0.0
        t0 = time.perf_counter()
        if det is not None and neutral is not None:
            pose, points = face_frame_points(det.pixels, neutral.shape_model, self.control, self.weights)
            t1 = time.perf_counter()
            faps = self.extractor(neutral).measure(points, pose, det.in_frame())
            t2 = time.perf_counter()
            timings["pose"] = (t1 - t0) * 1000.0
            timings["faps"] = (t2 - t1) * 1000.0
            confidence = 0.5 ** (pose.residual / _CONFIDENCE_HALF_CM)
        t2 = time.perf_counter()
        probabilities = frame_bytes = None
        if self.filter is not None:
            probabilities = np.asarray(self.filter.update(faps), dtype=np.float64)
            t3 = time.perf_counter()
            timings["dbn"] = (t3 - t2) * 1000.0
            # The head holds its last pose while the face is lost (no jump to frontal).
            angles = pose.angles if pose is not None else self._last_angles
            frame_bytes = encode_frame(probabilities, *angles)
            timings["send"] = (time.perf_counter() - t3) * 1000.0
        if pose is not None:
            self._last_angles = pose.angles
        return FrameResult(frame.index, frame.timestamp_s, frame.captured, det is not None, confidence,
                           pose.angles if pose is not None else None, faps, probabilities, frame_bytes,
                           timings, frame.name, det, pose)


def _tracked(frames, tracker: FaceTracker, stop: threading.Event | None, max_frames: int | None):
    n = 0
    for frame in frames:
        if (stop is not None and stop.is_set()) or (max_frames is not None and n >= max_frames):
            break
        t0 = time.perf_counter()
        det = tracker.track(frame.image, frame.timestamp_s)
        yield frame, det, (time.perf_counter() - t0) * 1000.0
        n += 1


def analyze_frames(source: Source | str, *, expression_filter=None, neutral: NeutralFace | str | None = None,
                   neutral_frames: int = 5, max_frames: int | None = None, stop: threading.Event | None = None,
                   measurer: FrameMeasurer | None = None, blendshapes: bool = True) -> Iterator[FrameResult]:
    """Analyse a frame sequence (VIDEO-mode tracking): yields one `FrameResult` per frame.

    neutral: a `NeutralFace`, "generic", a file path, or None (the first ``neutral_frames``
    faces of this source; their results are held back until the neutral is known, so
    every frame is measured against the same neutral).
    """
    own = isinstance(source, str)
    src = open_source(source) if own else source
    m = measurer or FrameMeasurer(expression_filter)
    fixed = neutral if isinstance(neutral, NeutralFace) else resolve_neutral(neutral, neutral_frames, **m.pose_points)
    # The landmarker loads before capture starts, so a live source drops nothing meanwhile.
    tracker = FaceTracker(video=True, blendshapes=blendshapes)
    frames = threaded_frames(src)
    try:
        with tracker:
            collector = None if fixed is not None else NeutralCollector(neutral_frames)
            held: list[tuple[Frame, Detection | None, float]] = []
            current = fixed
            for frame, det, track_ms in _tracked(frames, tracker, stop, max_frames):
                if current is None and collector is not None:
                    ready = collector.add(det)
                    if collector.detections:
                        held.append((frame, det, track_ms))
                        if not ready:
                            continue
                        current = collector.neutral(**m.pose_points)
                        log.info("neutral face: %s", current.description)
                        for item in held:
                            yield m.measure(*item[:2], current, item[2])
                        held.clear()
                        continue
                yield m.measure(frame, det, current, track_ms)
            if held:  # the source ended before enough neutral frames
                current = collector.neutral(**m.pose_points)
                for item in held:
                    yield m.measure(*item[:2], current, item[2])
    finally:
        frames.close()
        src.dropped += getattr(frames, "dropped", 0)
        if own:
            src.close()


def analyze_stills(source: Source | str, *, expression_filter=None, neutral: NeutralFace | str | None = GENERIC,
                   neutral_from_labels: str | Path | None = None, neutral_map: str | Path | None = None,
                   max_frames: int | None = None, stop: threading.Event | None = None,
                   measurer: FrameMeasurer | None = None, blendshapes: bool = False) -> Iterator[FrameResult]:
    """Each image its own short session (IMAGE-mode tracking, DBN from its prior).

    Neutral per image: from the labels TSV (its performer's neutral photos), from the
    map TSV, or the given fixed one (a `NeutralFace`, "generic" or a file).
    """
    own = isinstance(source, str)
    src = open_source(source) if own else source
    m = measurer or FrameMeasurer(expression_filter)
    tracker = FaceTracker(video=False, blendshapes=blendshapes)
    frames = threaded_frames(src)
    folder = Path(src.name) if Path(src.name).is_dir() else Path(src.name).parent
    try:
        with tracker:
            if neutral_from_labels:
                provider = LabelledNeutrals(neutral_from_labels, tracker, **m.pose_points).for_image
            elif neutral_map:
                provider = NeutralMap(neutral_map, tracker, **m.pose_points).for_image
            else:
                fixed = (neutral if isinstance(neutral, NeutralFace)
                         else resolve_neutral(neutral or GENERIC, **m.pose_points))
                provider = lambda _path: fixed  # noqa: E731
            for frame, det, track_ms in _tracked(frames, tracker, stop, max_frames):
                m.reset()
                yield m.measure(frame, det, provider(folder / frame.name if frame.name else folder), track_ms)
    finally:
        frames.close()
        src.dropped += getattr(frames, "dropped", 0)
        if own:
            src.close()


@dataclass
class AnalyzerConfig:
    """What ``python -m analyzer`` is asked to do (each field is a CLI flag)."""

    source: str
    connect: str | None = None
    record: str | None = None
    csv: str | None = None
    stats_json: str | None = None
    stills: bool = False
    neutral: str | None = None  # None: first frames (stills: generic); "generic"; a file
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
    pose_points: str = "procrustes"  # the 33 most rigid landmarks (default: less pitch bias) or "paper" (Sec. IV-C's 7 points)
    quiet: bool = False
    overwrite: bool = True
    queue_size: int = 64
    backoff_max_s: float = 5.0
    # Wait this long for the synthesizer before the first frame. None: 5 s for files and
    # stills (so a session holds every frame), 0 for live sources (never hold a camera back).
    wait_connect_s: float | None = None
    progress: bool = True
    extra: dict = field(default_factory=dict)


class Analyzer:
    """The daemon loop: one source, one session, all outputs. `run()` returns the stats dict."""

    def __init__(self, config: AnalyzerConfig):
        self.config = config
        self.stop_event = threading.Event()
        self.client = None
        self.stats_dict: dict | None = None

    def request_stop(self, *_args) -> None:
        self.stop_event.set()

    def run(self) -> dict:
        from analyzer.client import StreamClient
        from protocol.address import parse_host_port
        from analyzer.outputs import CsvSink, StageStats, write_stats_json
        from protocol.header import SessionHeader
        from protocol.recording import RecordingWriter

        cfg = self.config
        if (cfg.connect or cfg.record) and not cfg.use_model:
            raise ConfigError("--connect and --record send 9-byte frames, which need the expression model (drop --no-model)")
        endpoint = None
        if cfg.connect:
            try:
                endpoint = parse_host_port(cfg.connect)
            except ValueError as exc:
                raise ConfigError(f"--connect: {exc}") from None
        source = open_source(cfg.source, realtime=cfg.realtime, fps=cfg.fps, width=cfg.width, height=cfg.height)
        try:  # whatever fails before the outputs open, the source (a camera, a decoder) is released
            if cfg.stills and not source.still:
                raise ConfigError(f"--stills needs an image or a folder of images, got {cfg.source}")
            filt, fingerprint = load_expression_filter() if cfg.use_model else (None, None)
            header = None
            if fingerprint is not None:
                try:
                    header = SessionHeader(fps=source.fps, model_fingerprint=fingerprint,
                                           session_name=cfg.session_name or Path(str(source.name)).stem,
                                           source=str(source.name)[:200], frame_size=tuple(source.size))
                except LocalProtocolError as exc:  # e.g. an --fps the header cannot carry
                    raise ConfigError(f"session header: {exc}") from None
            control, weights = control_set(cfg.pose_points)
            # A fixed neutral face is resolved before any output file is opened: a bad
            # --neutral fails with nothing half-written.
            # A lone image has no "first frames" to be neutral: it gets the generic face.
            lone_still = source.still and source.frame_count == 1
            neutral = cfg.neutral or (GENERIC if cfg.stills or lone_still else None)
            if neutral is not None and not (cfg.stills and (cfg.neutral_from_labels or cfg.neutral_map)):
                neutral = resolve_neutral(neutral, cfg.neutral_frames, control=control, weights=weights)
        except BaseException:
            source.close()
            raise
        stats = StageStats()
        csv_sink = recorder = None
        previous = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, self.request_stop)
        bar = results = None
        try:
            if cfg.csv:
                csv_sink = CsvSink(cfg.csv, stills=source.still and cfg.stills)
            if cfg.record:
                recorder = RecordingWriter(cfg.record, header, overwrite=cfg.overwrite)
            if endpoint:
                self.client = StreamClient(*endpoint, header.encode(), queue_size=cfg.queue_size,
                                           backoff_max_s=cfg.backoff_max_s).start()
                wait = cfg.wait_connect_s if cfg.wait_connect_s is not None else (0.0 if source.live else 5.0)
                if wait > 0 and not self.client.streaming.wait(wait):
                    log.warning("no synthesizer at %s after %.1f s; analysing anyway", cfg.connect, wait)
            if cfg.progress and not cfg.quiet and not source.live:
                from tqdm import tqdm

                total = source.frame_count
                if cfg.max_frames is not None and total is not None:
                    total = min(total, cfg.max_frames)
                bar = tqdm(total=total, unit="frame", desc=Path(str(source.name)).name, leave=False)
            measurer = FrameMeasurer(filt, control=control, weights=weights)
            if cfg.stills:
                results = analyze_stills(source, neutral=neutral,
                                         neutral_from_labels=cfg.neutral_from_labels, neutral_map=cfg.neutral_map,
                                         max_frames=cfg.max_frames, stop=self.stop_event, measurer=measurer)
            else:
                results = analyze_frames(source, neutral=neutral, neutral_frames=cfg.neutral_frames,
                                         max_frames=cfg.max_frames, stop=self.stop_event, measurer=measurer)
            t_start = time.perf_counter()
            for r in results:
                t0 = time.perf_counter()
                if r.frame_bytes is not None:
                    if self.client is not None:
                        self.client.submit(r.frame_bytes, r.captured)
                    if recorder is not None:
                        recorder.write_frame(r.frame_bytes)
                done = time.perf_counter()
                if csv_sink is not None:
                    csv_sink.write(r)
                r.timings["send"] = r.timings.get("send", 0.0) + (done - t0) * 1000.0
                stats.add(r, done)
                if bar is not None:
                    bar.update(1)
            wall = time.perf_counter() - t_start
        finally:
            if results is not None:
                # Ends the decode thread and the landmarker now, not at garbage collection:
                # an error mid-loop must not release the source under a thread still reading it.
                results.close()
            if bar is not None:
                bar.close()
            if self.client is not None:
                self.client.close()
            if recorder is not None:
                recorder.close()
            if csv_sink is not None:
                csv_sink.close()
            source.close()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        extra = {"wall_s": round(wall, 3), "dropped_capture": source.dropped,
                 "interrupted": self.stop_event.is_set()}
        if self.client is not None:
            cs = self.client.stats
            from analyzer.outputs import median

            extra["network"] = {"sent": cs.sent, "dropped": cs.dropped, "dropped_offline": cs.dropped_offline,
                                "connections": cs.connections, "rejects": cs.rejects,
                                "latency_ms": median(cs.latencies_ms)}
            if self.client.fatal:
                extra["network"]["fatal"] = self.client.fatal
        self.stats_dict = stats.as_dict(extra)
        self.summary = stats.summary_line({k: v for k, v in extra.items() if k != "network"})
        if self.client is not None:
            self.summary += f" sent={extra['network']['sent']} net_dropped={extra['network']['dropped']}"
        if cfg.stats_json:
            write_stats_json(cfg.stats_json, self.stats_dict)
        return self.stats_dict
