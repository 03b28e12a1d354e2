"""The residual layer: k more bytes a frame for what six probabilities cannot carry.

No I/O; standard library only.  A session that negotiates the layer (header field
`header.FieldType.RESIDUAL` and flag `header.FLAG_RESIDUAL`) sends frames of
``9 + k`` bytes: the 9-byte frame of `protocol.frame`, then one byte per channel of the
layout the header names.  Speech, blinks and gaze come from the person, not from the
expression: the synthesizer rebuilds the expression from the probabilities as before and
lets these channels set the jaw, the lids and the eyes and correct the rest.

Each byte is a code: 0..254 is ``(code - zero) * step`` in the channel's unit, 255 means
"not measured this frame" (no face, an eye closed over its iris, a side turned away).
Values outside a channel's range are clamped to it.

Layout 1 (k = 7, 16 bytes a frame), chosen by measurement on video_dev (protocol README):

====  ==================  ============  =====  =====  =======================================
byte  channel             unit          zero   step   range
====  ==================  ============  =====  =====  =======================================
9     FAP 3 open_jaw      MNS           50     10     -500 .. 2040
10    left eye closure    IRISD         81     8      -648 .. 1384, FAPs 19 + 21
11    right eye closure   IRISD         81     8      -648 .. 1384, FAPs 20 + 22
12    FAPs 23/24 yaw      AU (1e-5 rad) 127    640    ±81280 AU = ±46.6°, both eyeballs
13    FAPs 25/26 pitch    AU            127    512    ±65024 AU = ±37.3°, both eyeballs
14    component 1         σ of the      127    4/127  ±4 σ
15    component 2         component     127    4/127  ±4 σ
====  ==================  ============  =====  =====  =======================================

An eye's closure is how far its lids came together, the upper lid's travel down plus the
lower one's up (1024 = shut): the synthesizer sets the upper lid (19, 20) to the closure less
the lower lid it rebuilds, so the avatar's eye is exactly as open as the person's, whatever the
lower lid's own estimate.

The two components are coordinates in a basis learned on real clips, shipped in the
coupled model file (so the model fingerprint in the header covers it): they correct every
other FAP the expression model rebuilds (`protocol.model.residual`).  Channel values are
in the FAP's own FAPU, so they mean the same on any face.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from .errors import LocalProtocolError

__all__ = [
    "MAX_RESIDUAL_BYTES", "EYEBALL_FAPS", "MISSING", "Channel", "LAYOUTS", "DEFAULT_LAYOUT", "Residual", "layout_channels",
    "describe_layouts",
]

MAX_RESIDUAL_BYTES = 7  # 9 + 7 = 16 bytes a frame at most
EYEBALL_FAPS = (23, 24, 25, 26)  # yaw_l, yaw_r, pitch_l, pitch_r eyeball: only this layer carries gaze
MISSING = 0xFF
_MAX_CODE = 254


@dataclass(frozen=True)
class Channel:
    """One byte of the residual layer.

    faps: the MPEG-4 FAPs this byte sets (a direct channel), or () for a learned component.
    unit: the FAPU name of ``faps`` (or "sigma" for a component).
    zero, step: value = (code - zero) * step, code 0..254.
    partner: a FAP the value includes: the byte carries FAP ``faps`` + FAP ``partner`` (an eye's
        closure: upper lid + lower lid), and the receiver sets ``faps`` to the value less its own
        ``partner``.
    """

    name: str
    faps: tuple[int, ...]
    unit: str
    zero: int
    step: float
    partner: int | None = None

    def measured(self, faps: Mapping[int, float | None]) -> float | None:
        """What the analyzer sends for these measured FAPs: the mean of ``faps`` that were measured
        (plus the partner, 0 if it was not), None if none was."""
        values = [faps[n] for n in self.faps if faps.get(n) is not None]
        if not values:
            return None
        extra = faps.get(self.partner) if self.partner is not None else None
        return sum(values) / len(values) + (extra or 0.0)

    def expected(self, rebuilt: Mapping[int, float]) -> float:
        """The channel's value the receiver's own FAPs imply (where the channel is missing)."""
        value = sum(rebuilt.get(n, 0.0) for n in self.faps) / len(self.faps)
        return value + (rebuilt.get(self.partner, 0.0) if self.partner is not None else 0.0)

    def apply(self, faps: dict[int, float], value: float) -> None:
        """Set this channel's FAPs in ``faps`` (the partner already final) from its value."""
        own = value - (faps.get(self.partner, 0.0) if self.partner is not None else 0.0)
        faps.update((n, float(own)) for n in self.faps)

    @property
    def low(self) -> float:
        return -self.zero * self.step

    @property
    def high(self) -> float:
        return (_MAX_CODE - self.zero) * self.step

    def encode(self, value: float | None) -> int:
        """The code of a value (clamped to the range, nearest step, halves up); None -> MISSING."""
        if value is None:
            return MISSING
        if not isinstance(value, numbers.Real) or not math.isfinite(value):
            raise LocalProtocolError(f"residual {self.name}: a finite number or None, got {value!r}")
        code = math.floor(float(value) / self.step + self.zero + 0.5)
        return min(_MAX_CODE, max(0, code))

    def decode(self, code: int) -> float | None:
        return None if code == MISSING else (code - self.zero) * self.step


_COMPONENT_STEP = 4.0 / 127

LAYOUTS: dict[int, tuple[Channel, ...]] = {
    1: (
        Channel("open_jaw", (3,), "MNS", 50, 10.0),
        Channel("closure_l_eye", (19,), "IRISD", 81, 8.0, partner=21),
        Channel("closure_r_eye", (20,), "IRISD", 81, 8.0, partner=22),
        Channel("yaw_eyeballs", (23, 24), "AU", 127, 640.0),
        Channel("pitch_eyeballs", (25, 26), "AU", 127, 512.0),
        Channel("component_1", (), "sigma", 127, _COMPONENT_STEP),
        Channel("component_2", (), "sigma", 127, _COMPONENT_STEP),
    ),
}
DEFAULT_LAYOUT = 1
assert all(len(channels) <= MAX_RESIDUAL_BYTES for channels in LAYOUTS.values())


def layout_channels(layout: int) -> tuple[Channel, ...]:
    """The channels of a known layout; `LocalProtocolError` for one this code does not know."""
    try:
        return LAYOUTS[layout]
    except KeyError:
        raise LocalProtocolError(f"residual layout {layout} is not known here (known: {sorted(LAYOUTS)})") from None


@dataclass(frozen=True)
class Residual:
    """The residual bytes of one frame, and the layout that gives them meaning.

    ``codes`` are the wire bytes; `values` decodes them (needs a known layout).  Any byte is
    a valid code, so only the length can be wrong.
    """

    layout: int
    codes: bytes

    def __post_init__(self) -> None:
        if not isinstance(self.layout, int) or not 1 <= self.layout <= 255:
            raise LocalProtocolError(f"residual layout must be an int in 1..255, got {self.layout!r}")
        if not isinstance(self.codes, (bytes, bytearray, memoryview)):
            raise LocalProtocolError("residual codes must be bytes")
        codes = bytes(self.codes)
        if not 1 <= len(codes) <= MAX_RESIDUAL_BYTES:
            raise LocalProtocolError(f"a residual is 1..{MAX_RESIDUAL_BYTES} bytes, got {len(codes)}")
        known = LAYOUTS.get(self.layout)
        if known is not None and len(codes) != len(known):
            raise LocalProtocolError(f"residual layout {self.layout} has {len(known)} bytes, got {len(codes)}")
        object.__setattr__(self, "codes", codes)

    @classmethod
    def from_values(cls, layout: int, values: Sequence[float | None]) -> "Residual":
        """Quantise one value per channel (None = not measured)."""
        channels = layout_channels(layout)
        if len(values) != len(channels):
            raise LocalProtocolError(f"residual layout {layout} has {len(channels)} channels, got {len(values)} values")
        return cls(layout, bytes(c.encode(v) for c, v in zip(channels, values)))

    @property
    def values(self) -> tuple[float | None, ...]:
        """One decoded value per channel, None where the analyzer measured nothing."""
        return tuple(c.decode(code) for c, code in zip(layout_channels(self.layout), self.codes))

    def encode(self) -> bytes:
        return self.codes


def describe_layouts() -> dict:
    """Every known layout as plain numbers (JSON-able), for a decoder in another language (the
    browser viewer): a channel's value is ``(code - zero) * step``, `MISSING` is not measured."""
    return {"missing": MISSING, "layouts": {str(n): [{"name": c.name, "faps": list(c.faps), "unit": c.unit,
                                                      "zero": c.zero, "step": c.step, "partner": c.partner}
                                                     for c in channels]
                                            for n, channels in LAYOUTS.items()}}
