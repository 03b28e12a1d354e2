"""Where the neutral face comes from: the session, the first frames, a file, the generic face, or labels.

* ``--neutral session`` (the default for videos and cameras): the first N faces are the
  *reference* (shape model, FAPUs, first zero points; `NeutralCollector`), and the person's
  calm face is then estimated as the session goes, per FAP (`analyzer.running_neutral`):
  nothing assumes the first frames are calm.
* ``--neutral first-frames``: the median of the first N frames that show a face, fixed (the
  paper's sequences start neutral).
* `neutral_from_file`: ``--neutral IMAGE_OR_VIDEO`` (a video gives its first N faces).
* `generic_neutral` (``--neutral generic``): MediaPipe's canonical face.
* `LabelledNeutrals`: for photo collections (``--neutral-from-labels labels.tsv``): each
  photo is measured against the median of its performer's neutral photos.  The TSV needs
  the columns ``path`` (relative to the TSV's folder), ``performer`` and ``posed_label``;
  neutral photos are those with posed_label ``neutral``.  This is how tcce_dev's
  labels_all.tsv marks them (file names ``PPTVaNN``, performance type 0 "calm").
* `NeutralMap` (``--neutral-map map.tsv``): explicit pairs, columns ``source`` and
  ``neutral`` (paths relative to the TSV; several neutrals separated by ``;``).
"""

from __future__ import annotations

import csv
import logging
from collections import defaultdict
from pathlib import Path

from analyzer.errors import NeutralError, SourceError
from analyzer.fapu import NeutralFace, generic_neutral, neutral_from_detections
from analyzer.sources import IMAGE_EXTENSIONS, VideoFileSource, read_image
from analyzer.tracker import Detection, FaceTracker

log = logging.getLogger(__name__)

GENERIC = "generic"
SESSION = "session"  # first faces as the reference, calm zero points learned as the session goes
FIRST_FRAMES = "first-frames"  # the first faces, fixed
SESSION_MODES = (SESSION, FIRST_FRAMES)


class NeutralCollector:
    """Collects the first ``count`` face detections of a sequence (capped by ``max_wait`` frames)."""

    def __init__(self, count: int = 5, max_wait: int | None = None):
        self.count = max(1, count)
        self.max_wait = max_wait if max_wait is not None else 3 * self.count
        self.detections: list[Detection] = []
        self.waited = 0  # frames since the first face

    def add(self, detection: Detection | None) -> bool:
        """Feed one frame's detection; True once enough is collected."""
        if detection is not None:
            self.detections.append(detection)
        if self.detections:
            self.waited += 1
        return len(self.detections) >= self.count or (self.detections and self.waited >= self.max_wait)

    def neutral(self, **pose_points) -> NeutralFace | None:
        """The neutral face; ``pose_points``: control/weights of `neutral_from_detections`."""
        if not self.detections:
            return None
        return neutral_from_detections(self.detections, f"median of the first {len(self.detections)} face frames",
                                       **pose_points)


def neutral_from_file(path: str | Path, frames: int = 5, mirror: bool = False, **pose_points) -> NeutralFace:
    """The neutral face of an image (``mirror``: read as stills are, `analyzer.mirror`), or of the
    first ``frames`` faces of a video."""
    path = Path(path)
    if not path.exists():
        raise NeutralError(f"{path}: neutral file not found")
    detections: list[Detection] = []
    if path.suffix.lower() in IMAGE_EXTENSIONS:
        with _still_tracker(mirror) as tracker:
            d = tracker.track(read_image(path))
        if d is not None:
            detections.append(d)
    else:
        try:
            source = VideoFileSource(path)
        except SourceError as exc:
            raise NeutralError(f"neutral video: {exc}") from None
        with source, FaceTracker(video=True, blendshapes=False) as tracker:
            for f in source.frames():
                d = tracker.track(f.image, f.timestamp_s)
                if d is not None:
                    detections.append(d)
                    if len(detections) >= frames:
                        break
                if f.index > 10 * frames:
                    break
    if not detections:
        raise NeutralError(f"{path}: no face found in the neutral {'image' if path.suffix.lower() in IMAGE_EXTENSIONS else 'video'}")
    return neutral_from_detections(detections, f"{path.name} ({len(detections)} face(s))", **pose_points)


def resolve_neutral(spec: str | None, frames: int = 5, mirror: bool = False, **pose_points) -> NeutralFace | None:
    """``--neutral`` value -> a fixed neutral face, or None for one found in the source itself
    (`SESSION` or `FIRST_FRAMES`; None and "" mean `SESSION`); ``mirror``: a photo is read as
    stills are (`analyzer.mirror`)."""
    if spec is None or spec == "" or spec in SESSION_MODES:
        return None
    if spec == GENERIC:
        return generic_neutral()
    return neutral_from_file(spec, frames, mirror, **pose_points)


def _still_tracker(mirror: bool):
    tracker = FaceTracker(video=False, blendshapes=False)
    if not mirror:
        return tracker
    from analyzer.mirror import MirroringTracker

    return MirroringTracker(tracker)


def _read_tsv(path: Path, required: tuple[str, ...]) -> list[dict[str, str]]:
    if not path.is_file():
        raise NeutralError(f"{path}: no such TSV file")
    with open(path, newline="") as f:
        reader = csv.DictReader(f, delimiter="\t")
        missing = [c for c in required if c not in (reader.fieldnames or [])]
        if missing:
            raise NeutralError(f"{path}: missing column(s) {', '.join(missing)} (has: {', '.join(reader.fieldnames or [])})")
        return list(reader)


class _PerImageNeutrals:
    """Caches one neutral face per group of neutral photos, tracked in IMAGE mode."""

    def __init__(self, tracker: FaceTracker | None = None, **pose_points):
        self._tracker = tracker
        self._pose_points = pose_points
        self._cache: dict[tuple[str, ...], NeutralFace | None] = {}
        self._fallback: NeutralFace | None = None

    def _neutral_of(self, paths: tuple[str, ...]) -> NeutralFace | None:
        if paths not in self._cache:
            own = self._tracker is None
            tracker = FaceTracker(video=False, blendshapes=False) if own else self._tracker
            try:
                dets = []
                for p in paths:
                    try:
                        d = tracker.track(read_image(Path(p)))
                    except SourceError as exc:
                        log.warning("neutral photo skipped: %s", exc)
                        continue
                    if d is not None:
                        dets.append(d)
            finally:
                if own:
                    tracker.close()
            self._cache[paths] = (neutral_from_detections(dets, "; ".join(Path(p).name for p in paths),
                                                          **self._pose_points)
                                  if dets else None)
            if not dets:
                log.warning("no face in the neutral photo(s) %s", ", ".join(paths))
        return self._cache[paths]

    def generic(self) -> NeutralFace:
        if self._fallback is None:
            self._fallback = generic_neutral()
        return self._fallback


class LabelledNeutrals(_PerImageNeutrals):
    """Per-performer neutral faces from a labels TSV (path, performer, posed_label)."""

    def __init__(self, tsv: str | Path, tracker: FaceTracker | None = None, neutral_label: str = "neutral",
                 **pose_points):
        super().__init__(tracker, **pose_points)
        tsv = Path(tsv)
        rows = _read_tsv(tsv, ("path", "performer", "posed_label"))
        self._performer: dict[str, str] = {}
        neutrals: dict[str, list[str]] = defaultdict(list)
        for row in rows:
            full = str((tsv.parent / row["path"]).resolve())
            self._performer[full] = row["performer"]
            self._performer.setdefault(Path(row["path"]).name, row["performer"])
            if row["posed_label"].strip().lower() == neutral_label:
                neutrals[row["performer"]].append(full)
        self._neutrals = {k: tuple(sorted(v)) for k, v in neutrals.items()}
        if not self._neutrals:
            raise NeutralError(f"{tsv}: no row has posed_label '{neutral_label}'")
        self._warned: set[str] = set()

    def for_image(self, path: str | Path) -> NeutralFace:
        path = Path(path)
        performer = self._performer.get(str(path.resolve())) or self._performer.get(path.name)
        neutral = None
        if performer is not None and performer in self._neutrals:
            neutral = self._neutral_of(self._neutrals[performer])
        if neutral is None:
            key = performer or path.name
            if key not in self._warned:
                self._warned.add(key)
                log.warning("%s: no neutral photo for performer %s; using the generic neutral", path.name, performer)
            return self.generic()
        return neutral


class NeutralMap(_PerImageNeutrals):
    """Explicit (source, neutral) pairs from a TSV; several neutrals per source separated by ';'."""

    def __init__(self, tsv: str | Path, tracker: FaceTracker | None = None, **pose_points):
        super().__init__(tracker, **pose_points)
        tsv = Path(tsv)
        self._map: dict[str, tuple[str, ...]] = {}
        for row in _read_tsv(tsv, ("source", "neutral")):
            neutrals = tuple(sorted(str((tsv.parent / n.strip()).resolve()) for n in row["neutral"].split(";") if n.strip()))
            self._map[str((tsv.parent / row["source"]).resolve())] = neutrals
            self._map.setdefault(Path(row["source"]).name, neutrals)

    def for_image(self, path: str | Path) -> NeutralFace:
        path = Path(path)
        paths = self._map.get(str(path.resolve())) or self._map.get(path.name)
        neutral = self._neutral_of(paths) if paths else None
        if neutral is None:
            log.warning("%s: no neutral in the map; using the generic neutral", path.name)
            return self.generic()
        return neutral
