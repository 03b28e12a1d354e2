"""The analyzer as a library: frames in, per-frame results (and 9-byte frames) out.

``analyze_frames(source, ...)`` / ``analyze_stills(source, ...)``: iterators of `FrameResult`
(index, timestamp, success, pose angles, FAP dict, probabilities, frame bytes), no subprocess
and no outputs.  The daemon loop that feeds them to the outputs is `analyzer.daemon`.

Stages per frame: decode and convert for the landmarker (a thread, `analyzer.capture`) ->
track (`analyzer.tracker`; a thread of its own for sequences) -> pose + Eq. 4 (`analyzer.pose`)
-> FAPs (`analyzer.faps`, gaze: `analyzer.residual.EyeballMeter`) -> DBN
(`protocol.model.ExpressionFilter`) -> encode (`protocol.frame.encode_frame`, and with the
residual layer `analyzer.residual.ResidualEncoder`) -> send, the last four in the caller's thread
(`FrameMeasurer.measure`, the seam where a further per-frame measure joins).  The stages
overlap on different frames, so a sequence is analysed at about the landmarker's own pace.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from analyzer.capture import Prefetcher, threaded_frames
from analyzer.errors import ConfigError
from analyzer.fapu import NeutralFace
from analyzer.mirror import MirroringTracker
from analyzer.faps import FapExtractor, ReliabilityLimits
from analyzer.neutral import FIRST_FRAMES, GENERIC, LabelledNeutrals, NeutralCollector, NeutralMap, resolve_neutral
from analyzer.pose import Pose, control_set, face_frame_points
from analyzer.residual import EyeballMeter, ResidualEncoder, signed_faps
from analyzer.running_neutral import CalmZeroPoints, reads_calm
from analyzer.sources import Frame, Source, open_source
from analyzer.tracker import Detection, FaceTracker
from protocol.facs import EXTRA_KEYS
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
    extras: the same for `protocol.facs.EXTRA_MEASURES` (the inner lip and more: read by a still's
      direct reading, written to the CSV, never corrected by the session's zero points).
    probabilities: (6,) in `protocol.vocabulary.EXPRESSIONS` order, None without a model.
    frame_bytes: the wire bytes (9, or 9 + k with the residual layer), None without a model.
    timings: stage -> milliseconds for this frame (read-only: what happens to the result
      later, such as sending it, is timed by whoever does it).
    dropped_before: frames the live capture dropped since the previous result.
    neutral: what the FAPs were measured against ("session", "first-frames", "generic", "file",
      "fixed", "labels", "map"; "" without a neutral).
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
    timings: Mapping[str, float]
    name: str = ""
    detection: Detection | None = None
    pose: Pose | None = None
    dropped_before: int = 0
    eyeballs: dict[int, float | None] | None = None  # gaze FAPs 23-26 in AU, None without a face
    neutral: str = ""
    extras: dict[str, float | None] | None = None


def load_expression_filter():
    """(filter, fingerprint) from the project's coupled expression model."""
    try:
        from protocol.model import ExpressionFilter, load_default_model
    except ImportError as exc:
        raise ConfigError(f"expression model unavailable ({exc}); use --no-model to output FAPs only") from None
    model = load_default_model()
    return ExpressionFilter(model), model.fingerprint


class FrameMeasurer:
    """Pose, FAPs, DBN and encoding for one session (the stateful per-frame core)."""

    def __init__(self, expression_filter=None, limits: ReliabilityLimits = ReliabilityLimits(),
                 control: np.ndarray | None = None, weights: np.ndarray | None = None,
                 residual: ResidualEncoder | None = None):
        if control is None:  # the analyzer's default set (its weights too)
            control, weights = control_set()
        self.filter = expression_filter
        self.residual = residual
        self.limits = limits
        self.control = control
        self.weights = weights
        self._meters: dict[int, tuple[FapExtractor, EyeballMeter, FapExtractor]] = {}
        # The neutral face must be calibrated with the same control points as the frames.
        self.pose_points = {"control": control, "weights": weights}
        self._last_angles = (0.0, 0.0, 0.0)
        # `analyze_frames` / `analyze_stills` set these: calm zero points learned over the session, or none.
        self.zero_points: CalmZeroPoints | None = None
        self.neutral_kind = "fixed"
        # frames the model read with its own / its generic FAP nodes (what the FAPs were measured against)
        self.evidence_frames = {"own": 0, "generic": 0}
        self.stills = False  # `analyze_stills` sets it: each image is classified on its own

    def meters(self, neutral: NeutralFace) -> tuple[FapExtractor, EyeballMeter, FapExtractor]:
        """The FAP extractor, the gaze meter and the extra measures' extractor against this neutral
        face, made once per neutral (stills may bring a neutral per performer)."""
        meters = self._meters.get(id(neutral))
        if meters is None or meters[0].neutral is not neutral:  # an id reused by another neutral
            meters = self._meters[id(neutral)] = (FapExtractor(neutral, self.limits), EyeballMeter(neutral, self.limits),
                                                  FapExtractor(neutral, self.limits, EXTRA_KEYS))
        return meters

    def _probabilities(self, faps, timestamp_s: float | None, evidence: str, det: Detection | None,
                       extras=None) -> np.ndarray:
        """P(Theta) for this frame: a video frame updates the filter; a still is classified on its
        own, with the model's still weight (`ExpressionFilter.classify`), as the model was
        evaluated, not tempered like one of 30 correlated video frames a second."""
        if faps is None:
            return np.asarray(self.filter.update(None, timestamp_s, evidence), dtype=np.float64)
        self.evidence_frames[evidence] += 1
        shapes = self._blendshapes(det, evidence)
        if self.stills:
            return np.asarray(self.filter.classify(faps, evidence, shapes, extras), dtype=np.float64)
        return np.asarray(self.filter.update(faps, timestamp_s, evidence, shapes), dtype=np.float64)

    def _blendshapes(self, det: Detection | None, evidence: str) -> np.ndarray | None:
        """A generic-measured frame's blendshape scores as the model's own estimate reads them (None: no such reading)."""
        estimate = self.filter.model.own_estimate
        if evidence != "generic" or estimate is None or det is None or det.blendshapes is None:
            return None
        return estimate.scores(det.named_blendshapes())

    def reset(self) -> None:
        if self.filter is not None:
            self.filter.reset()
        if self.residual is not None:
            self.residual.reset()
        self._last_angles = (0.0, 0.0, 0.0)

    def neutral_report(self) -> dict:
        """For the stats: what the FAPs were measured against, and the learned zero points."""
        out: dict = {"kind": self.neutral_kind, "model_evidence_frames": dict(self.evidence_frames)}
        if self.zero_points is not None:
            z = self.zero_points
            out.update(frames=z.frames, calm_frames=z.calm_frames,
                       zero_points_fapu={k: v for k, v in z.offsets().items() if v != 0.0})
        return out

    def measure(self, frame: Frame, det: Detection | None, neutral: NeutralFace | None,
                track_ms: float) -> FrameResult:
        timings = {"decode": frame.decode_ms, "track": track_ms}
        pose = faps = eyeballs = extras = None
        confidence = 0.0
        t0 = time.perf_counter()
        if det is not None and neutral is not None:
            pose, points = face_frame_points(det.pixels, neutral.shape_model, self.control, self.weights)
            t1 = time.perf_counter()
            in_frame = det.in_frame()
            fap_meter, gaze_meter, extra_meter = self.meters(neutral)
            raw = faps = fap_meter.measure(points, pose, in_frame)
            extras = extra_meter.measure(points, pose, in_frame)
            if self.zero_points is not None:
                faps = self.zero_points.correct(raw)
            eyeballs = gaze_meter.measure(points, pose, in_frame)
            t2 = time.perf_counter()
            timings["pose"] = (t1 - t0) * 1000.0
            timings["faps"] = (t2 - t1) * 1000.0
            confidence = 0.5 ** (pose.residual / _CONFIDENCE_HALF_CM)
        t2 = time.perf_counter()
        probabilities = frame_bytes = None
        if self.filter is not None:
            # Measured against the generic face, a person's resting shape reads as motion: the
            # model's generic FAP nodes, learned on FAPs measured that way, read those frames.
            evidence = "generic" if neutral is not None and neutral.generic else "own"
            probabilities = self._probabilities(faps, frame.timestamp_s, evidence, det, extras)
            t3 = time.perf_counter()
            timings["dbn"] = (t3 - t2) * 1000.0
            # The head holds its last pose while the face is lost (no jump to frontal).
            angles = pose.angles if pose is not None else self._last_angles
            frame_bytes = encode_frame(probabilities, *angles)
            if self.residual is not None:
                frame_bytes += self.residual.encode(signed_faps(faps, eyeballs), frame_bytes).encode()
            timings["send"] = (time.perf_counter() - t3) * 1000.0
        if pose is not None:
            self._last_angles = pose.angles
        if self.zero_points is not None and faps is not None:
            self.zero_points.observe(raw, frame.timestamp_s, reads_calm(probabilities))
        return FrameResult(frame.index, frame.timestamp_s, frame.captured, det is not None, confidence,
                           pose.angles if pose is not None else None, faps, probabilities, frame_bytes,
                           MappingProxyType(timings), frame.name, det, pose, frame.dropped_before, eyeballs,
                           self.neutral_kind if neutral is not None else "", extras)


def _landmarked(frames, tracker: FaceTracker, stop: threading.Event | None, max_frames: int | None):
    """(frame, the landmarker's result, input size, ms) per frame: the landmarker's thread's work."""
    n = 0
    for frame in frames:
        if (stop is not None and stop.is_set()) or (max_frames is not None and n >= max_frames):
            break
        t0 = time.perf_counter()
        prepared = frame.prepared if frame.prepared is not None else tracker.prepare(frame.image)
        result = tracker.landmark(prepared, frame.timestamp_s)
        yield frame, result, prepared.size, (time.perf_counter() - t0) * 1000.0
        n += 1


def _detections(landmarked):
    """(frame, detection, track_ms): the results as arrays, made in the caller's thread."""
    for frame, result, size, ms in landmarked:
        t0 = time.perf_counter()
        det = FaceTracker.detection(result, size)
        yield frame, det, ms + (time.perf_counter() - t0) * 1000.0


@contextlib.contextmanager
def _tracking(src: Source, tracker: FaceTracker, stop: threading.Event | None, max_frames: int | None,
              ahead: bool):
    """(frame, detection, track_ms) for each frame, in order, and every thread ended on exit.

    Decoding (and the landmarker's input, for files) runs in one thread; with ``ahead`` the
    landmarker runs in another, so frame n is measured while frame n+1 is tracked: on two
    cores the analyzer goes at the landmarker's own pace.  Without it the caller's thread
    tracks (it may then use the tracker itself between frames).  The landmarker is closed
    last, after the thread that calls it has ended.
    """
    frames = threaded_frames(src, prepare=tracker.prepare)
    landmarked = _landmarked(frames, tracker, stop, max_frames)
    worker = Prefetcher(landmarked, depth=2, name="track") if ahead else None
    try:
        yield _detections(worker if worker is not None else landmarked)
    finally:
        ended = worker.close(timeout_s=10.0) if worker is not None else True
        frames.close()
        if ended:
            tracker.close()
        else:  # closing it under a running call could crash the process; leave it to the exit
            log.warning("the landmarker thread did not stop; its landmarker is left open")


def video_tracker(blendshapes: bool = False, transform: bool = False) -> FaceTracker:
    """The landmarker as `analyze_frames` runs it (VIDEO mode), what the bench measures alone.

    A video measured against the person's own calm face reads neither the blendshapes nor the
    head matrix, and each costs time per frame (`lab.bench.analyzer`); either is one argument away
    for whoever needs it (`analyze_frames` asks for the blendshapes against the generic face).
    """
    return FaceTracker(video=True, blendshapes=blendshapes, transform=transform)


def analyze_frames(source: Source | str, *, expression_filter=None, neutral: NeutralFace | str | None = None,
                   neutral_frames: int = 5, max_frames: int | None = None, stop: threading.Event | None = None,
                   measurer: FrameMeasurer | None = None, blendshapes: bool = False,
                   transform: bool = False) -> Iterator[FrameResult]:
    """Analyse a frame sequence (VIDEO-mode tracking): yields one `FrameResult` per frame.

    neutral: a `NeutralFace`, "generic", a file path, "first-frames" (the first
    ``neutral_frames`` faces of this source; their results are held back until the neutral is
    known, so every frame is measured against the same neutral) or None / "session" (those
    faces as the reference, the calm zero points then learned as the session goes,
    `analyzer.running_neutral`).
    blendshapes, transform: also give each `Detection` the landmarker's blendshape scores,
    its facial transformation matrix.
    """
    own = isinstance(source, str)
    src = open_source(source) if own else source
    try:
        m = measurer or FrameMeasurer(expression_filter)
        fixed = (neutral if isinstance(neutral, NeutralFace)
                 else resolve_neutral(neutral, neutral_frames, **m.pose_points))
        # The landmarker loads before capture starts, so a live source drops nothing meanwhile.
        # measured against the generic face, the model reads the blendshapes too (`ExpressionModel.likelihood_many`)
        tracker = video_tracker(blendshapes or neutral == GENERIC, transform)
        m.neutral_kind = _neutral_kind(neutral)
        m.zero_points = CalmZeroPoints() if m.neutral_kind == "session" else None
        with _tracking(src, tracker, stop, max_frames, ahead=True) as tracked:
            if fixed is not None:
                for frame, det, track_ms in tracked:
                    yield m.measure(frame, det, fixed, track_ms)
            else:
                yield from against_first_faces(tracked, NeutralCollector(neutral_frames), m)
    finally:
        if own:
            src.close()


def _neutral_kind(spec: NeutralFace | str | None) -> str:
    """The CSV's and the stats' name for what a session is measured against."""
    if isinstance(spec, NeutralFace):
        return "fixed"
    if spec in (None, "", "session"):
        return "session"
    return spec if spec in (FIRST_FRAMES, GENERIC) else "file"


def against_first_faces(tracked, collector: NeutralCollector, m: FrameMeasurer) -> Iterator[FrameResult]:
    """Measure against the neutral of the first faces.  Frames before the first face go out
    at once (nothing to measure); from the first face on they are held until the collector
    is ready (or the source ends), then measured in order against that neutral."""
    held: list[tuple[Frame, Detection | None, float]] = []
    current: NeutralFace | None = None
    for frame, det, track_ms in tracked:
        if current is not None:
            yield m.measure(frame, det, current, track_ms)
            continue
        ready = collector.add(det)
        if not collector.detections:
            yield m.measure(frame, det, None, track_ms)
            continue
        held.append((frame, det, track_ms))
        if ready:
            current = collector.neutral(**m.pose_points)
            log.info("neutral face: %s", current.description)
            yield from (m.measure(f, d, current, ms) for f, d, ms in held)
            held.clear()
    if held:  # the source ended before enough neutral frames
        current = collector.neutral(**m.pose_points)
        yield from (m.measure(f, d, current, ms) for f, d, ms in held)


def analyze_stills(source: Source | str, *, expression_filter=None, neutral: NeutralFace | str | None = GENERIC,
                   neutral_from_labels: str | Path | None = None, neutral_map: str | Path | None = None,
                   max_frames: int | None = None, stop: threading.Event | None = None,
                   measurer: FrameMeasurer | None = None, blendshapes: bool = True,
                   mirror: bool = False) -> Iterator[FrameResult]:
    """Each image its own short session (IMAGE-mode tracking, DBN from its prior).

    The landmarker gives its blendshape scores by default: an image measured against the generic
    face (no calm photo of the person) is read with them (`ExpressionModel.likelihood_many`).
    With ``mirror`` each image and each calm photo is read twice, as it is and mirrored, and the
    two readings averaged (`analyzer.mirror`).

    Neutral per image: from the labels TSV (its performer's neutral photos), from the
    map TSV, or the given fixed one (a `NeutralFace`, "generic" or a file).
    """
    own = isinstance(source, str)
    src = open_source(source) if own else source
    try:
        m = measurer or FrameMeasurer(expression_filter)
        tracker = FaceTracker(video=False, blendshapes=blendshapes, transform=False)
        if mirror:
            tracker = MirroringTracker(tracker)
        folder = Path(src.name) if Path(src.name).is_dir() else Path(src.name).parent
        # Tracked in this thread: the per-image neutrals use the same landmarker between images.
        with _tracking(src, tracker, stop, max_frames, ahead=False) as tracked:
            m.zero_points, m.stills = None, True
            m.neutral_kind = ("labels" if neutral_from_labels else "map" if neutral_map
                              else _neutral_kind(neutral or GENERIC))
            if neutral_from_labels:
                provider = LabelledNeutrals(neutral_from_labels, tracker, **m.pose_points).for_image
            elif neutral_map:
                provider = NeutralMap(neutral_map, tracker, **m.pose_points).for_image
            else:
                fixed = (neutral if isinstance(neutral, NeutralFace)
                         else resolve_neutral(neutral or GENERIC, mirror=mirror, **m.pose_points))
                provider = lambda _path: fixed  # noqa: E731
            for frame, det, track_ms in tracked:
                m.reset()
                yield m.measure(frame, det, provider(folder / frame.name if frame.name else folder), track_ms)
    finally:
        if own:
            src.close()
