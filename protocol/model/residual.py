"""The residual layer's learned part, shared by both ends: what the component bytes mean.

A layered frame (`protocol.residual`) carries direct channels (jaw, upper lids, gaze) and
learned components.  Both ends compute the same *prediction* of every other FAP from what
they both know, the FAPs the expression model rebuilds from the probabilities (Eq. 11,
`FapSynthesizer`) and the direct channels:

    predicted_f = rebuilt_f + mean_f + sum_d gain_fd * direct_d          (f in `faps`)

(a direct channel the analyzer did not measure counts as the expression model's own value
of its FAP, 0 for gaze).  The analysis end sends the coordinates of what is left,

    z_f = (measured_f - predicted_f) / scale_f,   c = argmin_c sum_f observed (z_f - (W c)_f)^2,

in units of each component's spread (``component_scale``), and the synthesis end adds
``scale_f * (W c)_f`` back.  So the expression still comes from the model (a smile stays a
smile when the components are lost) while the layer moves what the person moves: the lower
lip with the jaw, the brows, a lopsided mouth.  The numbers are fitted on real clips by
``python -m lab.model.residual fit`` and live in ``residual_basis.json`` beside the model
pair, covered by the model fingerprint (`protocol.model.model`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from protocol.errors import LocalProtocolError
from protocol.residual import Channel, layout_channels

FORMAT = "ninebyte-residual-basis"
VERSION = 1
MIN_OBSERVED = 4  # fewer measured FAPs than this: the components are not sent (missing)


class ResidualError(ValueError):
    """A residual basis file is malformed (one-line message)."""


def _direct(layout: int) -> tuple[Channel, ...]:
    return tuple(c for c in layout_channels(layout) if c.faps)


def direct_vector(layout: int, values: Sequence[float | None], rebuilt: Mapping[int, float]) -> np.ndarray:
    """(d,) the direct channels' values (in layout order), the expression model's value of a
    channel's FAPs where the channel is missing (0 for the eyeballs, which it does not move)."""
    out = [channel.expected(rebuilt) if v is None else v for channel, v in zip(_direct(layout), values)]
    return np.asarray(out, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class ResidualBasis:
    """layout: the `protocol.residual` layout it gives meaning to.
    faps: (f,) the FAPs the components correct (none of them set by a direct channel).
    mean, scale: (f,) FAPU.  gain: (f, d) FAPU per unit of each direct channel, in layout order.
    components: (f, m) orthonormal columns W.  component_scale: (m,) the spread of each coordinate.
    """

    layout: int
    faps: tuple[int, ...]
    mean: np.ndarray
    scale: np.ndarray
    gain: np.ndarray
    components: np.ndarray
    component_scale: np.ndarray
    provenance: str = ""
    _index: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        direct = _direct(self.layout)
        m = sum(1 for c in layout_channels(self.layout) if not c.faps)
        f = len(self.faps)
        shapes = {"mean": (f,), "scale": (f,), "gain": (f, len(direct)), "components": (f, m),
                  "component_scale": (m,)}
        for name, shape in shapes.items():
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ResidualError(f"residual basis {name}: expected finite {shape}, got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if np.any(self.scale <= 0) or np.any(self.component_scale <= 0):
            raise ResidualError("residual basis scales must be > 0")
        carried = {n for c in direct for n in c.faps}
        if carried & set(self.faps) or len(set(self.faps)) != f:
            raise ResidualError("residual basis FAPs must be distinct and not set by a direct channel")
        self._index.update({n: i for i, n in enumerate(self.faps)})

    # ---- both ends ----------------------------------------------------------------------
    def direct_values(self, values: Sequence[float | None], rebuilt: Mapping[int, float]) -> np.ndarray:
        """(d,) the direct channels' values, the expression model's value where one is missing."""
        return direct_vector(self.layout, values, rebuilt)

    def predict(self, rebuilt: Mapping[int, float], direct: np.ndarray) -> np.ndarray:
        """(f,) what both ends expect of `faps` before the components."""
        base = np.array([rebuilt.get(n, 0.0) for n in self.faps], dtype=np.float64)
        return base + self.mean + self.gain @ direct

    # ---- the analysis end ---------------------------------------------------------------
    def coordinates(self, measured: Mapping[int, float | None], rebuilt: Mapping[int, float],
                    direct: np.ndarray) -> tuple[float | None, ...]:
        """The component channels' values (units of ``component_scale``), None when fewer than
        `MIN_OBSERVED` of `faps` were measured.  ``direct`` as the synthesis end will see it."""
        z = np.full(len(self.faps), np.nan)
        for n, i in self._index.items():
            v = measured.get(n)
            if v is not None and math.isfinite(v):
                z[i] = v
        seen = np.isfinite(z)
        m = self.components.shape[1]
        if seen.sum() < MIN_OBSERVED:
            return (None,) * m
        z = (z - self.predict(rebuilt, direct)) / self.scale
        w = self.components[seen]
        c = np.linalg.lstsq(w, z[seen], rcond=None)[0]  # = W^T z when every FAP was measured
        return tuple(float(x) for x in c / self.component_scale)

    # ---- the synthesis end --------------------------------------------------------------
    def apply(self, rebuilt: Mapping[int, float], values: Sequence[float | None]) -> dict[int, float]:
        """Every FAP of one frame: the expression model's ``rebuilt`` FAPs with the decoded channel
        ``values`` (one per channel of the layout, None = missing) laid over them."""
        channels = layout_channels(self.layout)
        direct_values = [v for c, v in zip(channels, values) if c.faps]
        coords = np.array([0.0 if v is None else v for c, v in zip(channels, values) if not c.faps])
        direct = self.direct_values(direct_values, rebuilt)
        out = dict(rebuilt)
        corrected = self.predict(rebuilt, direct) + self.scale * (self.components @ (coords * self.component_scale))
        out.update(zip(self.faps, corrected.tolist()))
        for channel, v in zip(_direct(self.layout), direct):  # after the partners (lower lids) are final
            channel.apply(out, float(v))
        return out

    # ---- file ---------------------------------------------------------------------------
    def json_object(self) -> dict:
        direct = _direct(self.layout)
        return {
            "format": FORMAT, "version": VERSION, "layout": self.layout,
            "direct": [c.name for c in direct],
            "faps": {str(n): {"mean": float(self.mean[i]), "scale": float(self.scale[i]),
                              "gain": [float(g) for g in self.gain[i]],
                              "components": [float(w) for w in self.components[i]]}
                     for i, n in enumerate(self.faps)},
            "component_scale": [float(s) for s in self.component_scale],
            "provenance": self.provenance,
        }

    def canonical_json(self) -> bytes:
        return json.dumps(self.json_object(), sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                          allow_nan=False).encode("ascii")

    @classmethod
    def from_json(cls, obj: Mapping, where: str = "residual basis") -> "ResidualBasis":
        if obj.get("format") != FORMAT or obj.get("version") != VERSION:
            raise ResidualError(f"{where}: not a {FORMAT} v{VERSION} file")
        try:
            layout = int(obj["layout"])
            if [c.name for c in _direct(layout)] != list(obj["direct"]):
                raise ResidualError(f"{where}: direct channels {obj['direct']} do not match layout {layout}")
            rows = sorted(obj["faps"].items(), key=lambda kv: int(kv[0]))
            return cls(layout, tuple(int(k) for k, _ in rows), [r["mean"] for _, r in rows],
                       [r["scale"] for _, r in rows], [r["gain"] for _, r in rows],
                       [r["components"] for _, r in rows], obj["component_scale"], str(obj.get("provenance", "")))
        except (KeyError, TypeError, ValueError, LocalProtocolError) as exc:
            if isinstance(exc, ResidualError):
                raise
            raise ResidualError(f"{where}: malformed ({type(exc).__name__}: {exc})") from None


def apply_residual(rebuilt: Mapping[int, float], residual, basis: ResidualBasis | None) -> dict[int, float]:
    """The FAPs of one layered frame: ``rebuilt`` (the expression model's, from its
    probabilities) with the frame's `protocol.residual.Residual` laid over them.  Without a
    basis for its layout (a model without ``residual_basis.json``) only the direct channels
    apply; a missing direct channel leaves the expression model's value."""
    values = residual.values
    if basis is not None and basis.layout == residual.layout:
        return basis.apply(rebuilt, values)
    out = dict(rebuilt)
    for channel, v in zip(layout_channels(residual.layout), values):
        if channel.faps and v is not None:
            channel.apply(out, float(v))
    return out
