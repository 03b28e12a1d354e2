"""The DBN's temporal link P(Theta_t | Theta_t-1) (Fig. 9), as the model file stores it.

Stay-or-relax-to-uniform: over an interval dt the expression is kept with probability
``stay(dt)`` and otherwise redrawn uniformly, i.e. P(Theta_t = j | Theta_t-1 = i) =
stay(dt) [i == j] + (1 - stay(dt)) / 6.  Uniform Theta is neutral (the paper's definition), so
without evidence the distribution relaxes toward neutral, its distance to uniform shrinking
by stay(dt).  The rate is continuous in time: ``stay`` is the value for one frame at ``fps``,
and stay(dt) = stay ** (dt * fps), so a 25 fps clip, a 30 fps camera and a dropped frame all
get the same decay per second.

``evidence_weight`` tempers each video frame's likelihood, P(e_t | Theta_t) ** w: consecutive
frames of a face are far from independent given Theta (the same smile, measured again 33 ms
later), so the filter must not count each of them as fresh evidence.  It is the temporal
counterpart of the still-photo weight (`ExpressionModel.evidence_weight`), and both numbers
are learned from the CK+ sequences (`lab.model.dynamics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MODEL_NAME = "stay_or_relax_to_uniform"
DEFAULT_FPS = 30.0


@dataclass(frozen=True)
class Transition:
    stay: float  # per frame at `fps`, in [0, 1]
    fps: float = DEFAULT_FPS
    evidence_weight: float | None = None  # None: the model's still-photo weight

    def __post_init__(self):
        if not 0.0 <= float(self.stay) <= 1.0:
            raise ValueError("transition stay probability must be in [0, 1]")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError("transition fps must be a positive number")
        w = self.evidence_weight
        if w is not None and not 0.0 < float(w) <= 1.0:
            raise ValueError("transition evidence weight must be in (0, 1]")

    def stay_over(self, dt_s: float) -> float:
        """stay(dt) for an interval of dt_s seconds (dt <= 0: no time passed, 1)."""
        if dt_s <= 0 or self.stay == 1.0:
            return 1.0
        if self.stay == 0.0:
            return 0.0
        return self.stay ** (dt_s * self.fps)

    @property
    def time_constant_s(self) -> float:
        """Seconds for the distance to neutral to shrink by e without evidence."""
        return math.inf if self.stay >= 1.0 else (0.0 if self.stay <= 0.0 else -1.0 / (self.fps * math.log(self.stay)))

    def json_object(self) -> dict:
        out = {"model": MODEL_NAME, "stay": float(self.stay), "fps": float(self.fps),
               "doc": "P(Theta_t=j | Theta_t-1=i) = s*[i==j] + (1-s)/6 with s = stay ** (dt * fps) for a "
                      "frame interval dt (s). Uniform Theta is neutral, so with no face (prediction only) "
                      "the distribution relaxes toward neutral. evidence_weight w: each video frame's "
                      "likelihood counts as P(e_t | Theta_t) ** w (consecutive frames are correlated); "
                      "absent: the still-photo weight."}
        if self.evidence_weight is not None:
            out["evidence_weight"] = float(self.evidence_weight)
        return out

    @classmethod
    def from_json(cls, obj: dict) -> Transition:
        if obj.get("model", MODEL_NAME) != MODEL_NAME:
            raise ValueError(f"unknown transition model {obj.get('model')!r}")
        w = obj.get("evidence_weight")
        return cls(float(obj["stay"]), float(obj.get("fps", DEFAULT_FPS)), None if w is None else float(w))
