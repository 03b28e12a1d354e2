"""The analysis end of the residual layer: gaze from the irises, and the k bytes per frame.

Gaze (FAPs 23-26, yaw and pitch of each eyeball, in AU = 1e-5 rad).  In the pose-free face
frame the iris centre (MediaPipe 473 / 468, feature points 3.5 / 3.6) moves against the
midpoint of its eye's corners as the eyeball turns; relative to the neutral face's position
(the person looking at the camera) it is the sine of the angle times the radius the iris
centre turns on::

    yaw = asin(dx / R), pitch = asin(-dy / R),   R = EYEBALL_RADIUS_RATIO * neutral eye width

FAP 23/24 are positive toward the face's own left (+x), 25/26 downward (-y).  An eye more
than half closed hides its iris (the landmarker then guesses), so its gaze is missing, as
it is for points outside the image or a side turned away (`analyzer.faps` limits).

`ResidualEncoder` turns one frame's measurements into the layer's bytes (`protocol.residual`):
the jaw and each eye's closure as measured, the gaze of both eyes together (they turn together;
vergence at screen distance is below the measurement noise), held while the eyes are closed
(the eyeball does not snap to the centre during a blink), and the learned components of what
the expression model and these channels leave unexplained (`protocol.model.residual`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from analyzer.fapu import NeutralFace
from analyzer.faps import ReliabilityLimits
from analyzer.pose import Pose
from protocol.feature_points import landmark
from protocol.frame import decode_frame
from protocol.residual import DEFAULT_LAYOUT, EYEBALL_FAPS, Channel, Residual, layout_channels
from protocol.vocabulary import ANGULAR_UNIT_RAD

# The iris centre turns on a circle of about 10 mm (it sits ~3.5 mm behind the cornea's apex,
# the eye rotates ~13.5 mm behind it) in an eye ~25-30 mm wide from corner to corner.
EYEBALL_RADIUS_RATIO = 0.40
OPEN_FOR_GAZE = 0.5  # lid opening, as a share of the neutral's, below which the iris is hidden

# (yaw FAP, pitch FAP, iris, outer corner, inner corner, upper lid, lower lid, side sign)
_EYES = ((23, 25, "3.5", "3.7", "3.11", "3.1", "3.3", +1), (24, 26, "3.6", "3.8", "3.12", "3.2", "3.4", -1))


class EyeballMeter:
    """Measures FAPs 23-26 against one neutral face: ``measure(points, pose, in_frame)``."""

    def __init__(self, neutral: NeutralFace, limits: ReliabilityLimits = ReliabilityLimits()):
        self.neutral = neutral
        self.limits = limits
        n = neutral.points
        self._eyes = []
        for yaw_fap, pitch_fap, iris, outer, inner, top, bottom, side in _EYES:
            idx = [landmark(p) for p in (iris, outer, inner, top, bottom)]
            rest = n[idx[0]] - 0.5 * (n[idx[1]] + n[idx[2]])
            width = float(np.linalg.norm(n[idx[1], :2] - n[idx[2], :2]))
            opening = float(n[idx[3], 1] - n[idx[4], 1])
            self._eyes.append((yaw_fap, pitch_fap, idx, rest, EYEBALL_RADIUS_RATIO * width, opening, side))

    def measure(self, points: np.ndarray, pose: Pose, in_frame: np.ndarray | None = None) -> dict[int, float | None]:
        """{23: yaw left, 24: yaw right, 25: pitch left, 26: pitch right} in AU, None = not measured."""
        out: dict[int, float | None] = {}
        too_far = abs(pose.yaw) > self.limits.max_pose_deg or abs(pose.pitch) > self.limits.max_pose_deg
        for yaw_fap, pitch_fap, idx, rest, radius, opening, side in self._eyes:
            turned_away = side * pose.yaw > self.limits.side_limit_deg  # yaw > 0 turns the left side away
            hidden = in_frame is not None and not in_frame[idx].all()
            closed = not (points[idx[3], 1] - points[idx[4], 1]) > OPEN_FOR_GAZE * opening
            if too_far or turned_away or hidden or closed:
                out[yaw_fap] = out[pitch_fap] = None
                continue
            d = points[idx[0]] - 0.5 * (points[idx[1]] + points[idx[2]]) - rest
            out[yaw_fap] = math.asin(max(-1.0, min(1.0, d[0] / radius))) / ANGULAR_UNIT_RAD
            out[pitch_fap] = math.asin(max(-1.0, min(1.0, -d[1] / radius))) / ANGULAR_UNIT_RAD
        return out


class ResidualEncoder:
    """One session's residual bytes, frame by frame (it holds the gaze across blinks).

    ``synthesizer``: the expression model's `protocol.model.FapSynthesizer` (its model's
    residual basis gives the components; without one they are sent as missing).
    """

    def __init__(self, synthesizer, layout: int = DEFAULT_LAYOUT):
        self.layout = layout
        self.channels = layout_channels(layout)
        self.synthesizer = synthesizer
        basis = synthesizer.model.residual
        self.basis = basis if basis is not None and basis.layout == layout else None
        self._held: dict[tuple[int, ...], float] = {}

    def reset(self) -> None:
        self._held.clear()

    def direct_value(self, channel: Channel, measured: Mapping[int, float | None]) -> float | None:
        """A direct channel's value (`protocol.residual.Channel.measured`); the gaze is held."""
        value = channel.measured(measured)
        gaze = channel.faps[0] in EYEBALL_FAPS
        if value is not None and gaze:
            self._held[channel.faps] = value
        return self._held.get(channel.faps) if value is None and gaze else value

    def encode(self, measured: Mapping[int, float | None] | None, frame_bytes: bytes) -> Residual:
        """The residual of one frame: ``measured`` signed FAP values by FAP number (None: no face),
        ``frame_bytes`` the 9 bytes sent with it (the synthesis end rebuilds from those)."""
        measured = measured or {}
        values: list[float | None] = []
        for channel in self.channels:
            if channel.faps:
                v = self.direct_value(channel, measured)
                values.append(channel.decode(channel.encode(v)))  # as the synthesis end will read it
        components: tuple[float | None, ...] = (None,) * (len(self.channels) - len(values))
        if self.basis is not None and measured:
            rebuilt = self.synthesizer.fap_values(np.asarray(decode_frame(frame_bytes).probabilities))
            direct = self.basis.direct_values(values, rebuilt)
            components = self.basis.coordinates(measured, rebuilt, direct)
        return Residual.from_values(self.layout, [*values, *components])


def signed_faps(measures: Mapping[str, float | None] | None,
                eyeballs: Mapping[int, float | None] | None) -> dict[int, float | None] | None:
    """Signed FAP values by number from the analyzer's measures (the base keys, not the "_"
    variants, which are the same distances negated) and the eyeball FAPs; None without a face."""
    if measures is None:
        return None
    out: dict[int, float | None] = {int(k): v for k, v in measures.items() if not k.endswith("_")}
    out.update(eyeballs or {})
    return out
