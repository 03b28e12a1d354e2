"""The rebuilt FAPs as ARKit's 52 blendshape weights, in Live Link Face's CSV layout.

So Unreal's Live Link, VSeeFace-style apps and any rig with ARKit-named shapes can be driven
by a 9-byte stream.  Every weight comes from the FAP values the synthesizer posed its own
face with (`pipeline.RenderedFrame.fap_values`), one rule per shape (`RULES`):

* a rule takes the FAPs' signed values in one direction (e.g. FAP 59 > 0: the left lip
  corner raised -> MouthSmileLeft; FAP 59 < 0 -> MouthFrownLeft), combined by their mean or
  their largest;
* divided by a full scale: for expression-driven shapes the largest amplitude the expression
  model gives that FAP in that direction at any expression's apex (`f_max` of the model file:
  a full smile is MouthSmile 1); for the lids the neutral eye's opening, 1024 IRISD (an upper
  lid that travels it has shut the eye: EyeBlink 1); for gaze 45 degrees;
* clipped to 0..1.

The head pose columns are the received yaw/pitch/roll in radians (signs of
`protocol.pose_convention`: yaw > 0 turns the nose to the face's own left, pitch > 0 down,
roll > 0 toward the right shoulder); the eye columns are FAPs 23-26 in radians (0 unless the
residual layer carries gaze).  "Left" is the face's own left, as in ARKit and in MPEG-4.
The shapes no FAP drives (`UNCOVERED`) are written as 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocol.facs import MEASURES
from protocol.row_files import RowFile
from protocol.vocabulary import ANGULAR_UNIT_RAD, FAPU_DIVISOR

# ARKit's 52 shapes, as Live Link Face names and orders its CSV columns.
SHAPES = (
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft", "EyeSquintLeft",
    "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight", "EyeLookOutRight", "EyeLookUpRight",
    "EyeSquintRight", "EyeWideRight", "JawForward", "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel",
    "MouthPucker", "MouthRight", "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft",
    "MouthFrownRight", "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft", "MouthPressRight",
    "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft", "MouthUpperUpRight", "BrowDownLeft",
    "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft",
    "CheekSquintRight", "NoseSneerLeft", "NoseSneerRight", "TongueOut",
)
ROTATIONS = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw",
             "RightEyePitch", "RightEyeRoll")
COLUMNS = ("Timecode", "BlendShapeCount", *SHAPES, *ROTATIONS)

EYE_CLOSED = FAPU_DIVISOR  # IRISD: the neutral eye's opening (Table II: IRISD is 1/1024 of it)
AU_RADIANS = ANGULAR_UNIT_RAD
GAZE_FULL = math.radians(45.0) / AU_RADIANS  # AU: EyeLook* 1


@dataclass(frozen=True)
class Rule:
    """terms: (FAP, +1 or -1) pairs, each the FAP's value in that direction (0 the other way);
    combine: "mean" or "max" of the terms; scale: "apex" (the model's largest apex amplitude
    of the terms), "lid" (`EYE_CLOSED`) or "gaze" (`GAZE_FULL`)."""

    terms: tuple[tuple[int, int], ...]
    combine: str = "mean"
    scale: str = "apex"


def _sides(left: Rule, right: Rule, name: str) -> dict[str, Rule]:
    return {f"{name}Left": left, f"{name}Right": right}


def _one(fap: int, sign: int = 1, scale: str = "apex") -> Rule:
    return Rule(((fap, sign),), scale=scale)


RULES: dict[str, Rule] = {
    **_sides(_one(19, 1, "lid"), _one(20, 1, "lid"), "EyeBlink"),  # upper lid down
    **_sides(_one(19, -1), _one(20, -1), "EyeWide"),  # upper lid up
    **_sides(_one(21), _one(22), "EyeSquint"),  # lower lid up
    # FAPs 23/24 > 0 turn an eyeball toward the face's left: out for the left eye, in for the right
    **_sides(_one(23, 1, "gaze"), _one(24, -1, "gaze"), "EyeLookOut"),
    **_sides(_one(23, -1, "gaze"), _one(24, 1, "gaze"), "EyeLookIn"),
    **_sides(_one(25, 1, "gaze"), _one(26, 1, "gaze"), "EyeLookDown"),  # 25/26 > 0: down
    **_sides(_one(25, -1, "gaze"), _one(26, -1, "gaze"), "EyeLookUp"),
    "JawOpen": _one(3),
    "MouthPucker": Rule(((16, 1), (17, 1))),  # both lips pushed forward
    **_sides(_one(59), _one(60), "MouthSmile"),  # lip corner raised
    **_sides(_one(59, -1), _one(60, -1), "MouthFrown"),  # lip corner lowered
    **_sides(_one(53), _one(54), "MouthStretch"),  # lip corner pulled outward
    "MouthShrugLower": _one(18),  # chin boss pushed up
    **_sides(Rule(((4, 1), (5, 1))), Rule(((4, 1), (5, 1))), "MouthPress"),  # the lips pressed together
    **_sides(_one(5, -1), _one(5, -1), "MouthLowerDown"),  # lower lip down
    **_sides(_one(4, -1), _one(4, -1), "MouthUpperUp"),  # upper lip up
    # the inner brow down, or drawn toward the middle (FAPs 37/38 > 0 squeeze)
    **_sides(Rule(((31, -1), (37, 1)), "max"), Rule(((32, -1), (38, 1)), "max"), "BrowDown"),
    "BrowInnerUp": Rule(((31, 1), (32, 1))),
    **_sides(_one(35), _one(36), "BrowOuterUp"),
    **_sides(_one(41), _one(42), "CheekSquint"),
    **_sides(_one(61), _one(62), "NoseSneer"),
}
UNCOVERED = tuple(s for s in SHAPES if s not in RULES)
assert set(RULES) <= set(SHAPES)


def apex_amplitudes(synthesizer) -> dict[tuple[int, int], float]:
    """(FAP, direction) -> the largest Eq. 11 amplitude the model gives it at any expression's apex."""
    f_max = np.asarray(synthesizer.f_max, float).max(axis=0)
    out: dict[tuple[int, int], float] = {}
    for j, key in enumerate(synthesizer.measure_keys):
        m = MEASURES[key]
        direction = -1 if m.opposite else 1
        out[(m.fap, direction)] = max(out.get((m.fap, direction), 0.0), float(f_max[j]))
    return out


class ArkitMapping:
    """``mapping(fap_values) -> (52,) weights in SHAPES order``, scales from one expression model."""

    def __init__(self, synthesizer):
        apex = apex_amplitudes(synthesizer)
        self._rules = []
        for name in SHAPES:
            rule = RULES.get(name)
            if rule is None:
                self._rules.append(None)
                continue
            if rule.scale == "apex":  # a direction the model never moves: the other direction's apex
                full = max(apex.get((f, s), apex.get((f, -s), 0.0)) for f, s in rule.terms)
            else:
                full = EYE_CLOSED if rule.scale == "lid" else GAZE_FULL
            self._rules.append((rule, full))

    def __call__(self, fap_values: Mapping[int, float]) -> np.ndarray:
        out = np.zeros(len(SHAPES))
        for i, entry in enumerate(self._rules):
            if entry is None:
                continue
            rule, full = entry
            parts = [max(0.0, sign * float(fap_values.get(fap, 0.0))) for fap, sign in rule.terms]
            value = max(parts) if rule.combine == "max" else sum(parts) / len(parts)
            out[i] = value / full if full > 0 else 0.0
        return np.clip(out, 0.0, 1.0)


def rotations(frame, fap_values: Mapping[int, float]) -> list[float]:
    """The nine rotation columns, radians."""
    eye = lambda fap: float(fap_values.get(fap, 0.0)) * AU_RADIANS  # noqa: E731
    return [math.radians(frame.yaw), math.radians(frame.pitch), math.radians(frame.roll),
            eye(23), eye(25), 0.0, eye(24), eye(26), 0.0]


def timecode(index: int, fps: float) -> str:
    """Live Link Face's HH:MM:SS:FF.mmm (FF the frame within its second, .mmm a fraction of a frame)."""
    t = index / fps
    whole = math.floor(t + 1e-9)
    frames = (t - whole) * fps
    ff = math.floor(frames + 1e-6)
    sub = min(999, round((frames - ff) * 1000))
    return f"{whole // 3600:02d}:{whole // 60 % 60:02d}:{whole % 60:02d}:{ff:02d}.{sub:03d}"


class ArkitCsvSink:
    """A sink (`synthesizer.sinks`) writing one Live Link Face CSV row per rendered frame."""

    def __init__(self, path: Path | str, fps: float, mapping: ArkitMapping):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps, self.mapping = fps, mapping
        self._rows = RowFile(self.path, COLUMNS)
        self.rows = 0

    def write(self, index: int, frame, rendered) -> None:
        weights = self.mapping(rendered.fap_values)
        # to the OS per row: a crash of this process loses no row
        self._rows.write([timecode(index, self.fps), len(SHAPES) + len(ROTATIONS),
                          *(f"{w:.6f}" for w in weights),
                          *(f"{r:.6f}" for r in rotations(frame, rendered.fap_values))])
        self.rows += 1

    def close(self) -> None:
        self._rows.close()
