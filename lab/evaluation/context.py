"""What every experiment is handed: the output folder, the analysed clips (cached), the model,
and the runs several experiments share; `Unavailable` for what one cannot do here."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lab.evaluation.clips import AnalysedClip, ClipUnavailable, analyse, clip_name, code_version, real_clips
from lab.evaluation.system import ModelUnavailable, filter_probabilities, load_model, nine_byte_fidelity

log = logging.getLogger(__name__)

SMILE_CLIPS = ("d0", "demo")  # clips that go neutral -> smile, best first


class Unavailable(RuntimeError):
    """An experiment cannot run here; the message is the one-line reason."""


@dataclass
class Context:
    out: Path
    max_frames: int = 360
    clips_filter: tuple[str, ...] = ()
    _clips: dict[str, AnalysedClip] | None = None
    clip_notes: list[str] = field(default_factory=list)
    _memo: dict = field(default_factory=dict)

    @property
    def figures(self) -> Path:
        return self.out / "figures"

    @property
    def cache(self) -> Path:
        return self.out / "cache"

    def model(self):
        try:
            return load_model()
        except ModelUnavailable as exc:
            raise Unavailable(str(exc)) from None

    @property
    def version(self) -> str:
        if "version" not in self._memo:
            self._memo["version"] = code_version()
        return self._memo["version"]

    def clips(self) -> dict[str, AnalysedClip]:
        if self._clips is None:
            self._clips = {}
            for path in real_clips():
                name = clip_name(path)
                if self.clips_filter and name not in self.clips_filter:
                    continue
                try:
                    clip = analyse(path, self.cache, self.max_frames, self.version)
                except ClipUnavailable as exc:
                    self.clip_notes.append(str(exc))
                    log.warning("%s", exc)
                    continue
                if clip.n_frames > self.max_frames:
                    self.clip_notes.append(f"{name}: capped at {self.max_frames} of {clip.n_frames} frames")
                    clip = replace(clip, measures=clip.measures[: self.max_frames],
                                   probabilities=clip.probabilities[: self.max_frames],
                                   pose_deg=clip.pose_deg[: self.max_frames],
                                   eyeballs=None if clip.eyeballs is None else clip.eyeballs[: self.max_frames])
                self._clips[name] = clip
        if not self._clips:
            raise Unavailable("no clip could be analysed (" + "; ".join(self.clip_notes or ["no clips found"]) + ")")
        return self._clips

    def smile_clip(self) -> AnalysedClip:
        clips = self.clips()
        for name in SMILE_CLIPS:
            if name in clips:
                return clips[name]
        raise Unavailable(f"none of the smiling clips {SMILE_CLIPS} could be analysed")

    def analysis_probabilities(self, clip: AnalysedClip) -> np.ndarray:
        """The analysis DBN's output on the clip's measured FAPs (recomputed, fresh filter)."""
        key = ("p", clip.name)
        if key not in self._memo:
            self._memo[key] = filter_probabilities(clip.measures, self.model(), clip.fps)
        return self._memo[key]

    def nine_byte(self, clip: AnalysedClip):
        """The clip through the 9-byte wire and the synthesis end: (received, p_syn, bytes)."""
        key = ("9b", clip.name)
        if key not in self._memo:
            p = self.analysis_probabilities(clip)
            self._memo[key] = nine_byte_fidelity(p, clip.pose_deg, self.model(), clip.fps)
        return self._memo[key]


def dominant(p: np.ndarray) -> int:
    """The expression that rises most above uniform anywhere in the run."""
    return int(np.argmax(np.nanmax(p, axis=0)))
