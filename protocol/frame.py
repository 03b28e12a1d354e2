"""The 9-byte frame: six expression probabilities and the head pose (and the residual layer).

No I/O; standard library only.  One frame per video frame, encoded the moment it
is known (zero coding delay: no frame depends on another).

Layout (``FRAME_SIZE`` = 9 bytes, no padding, no byte-order issue — every field is
one byte):

====  =====  ==============================================================
byte  type   meaning
====  =====  ==============================================================
0-5   uint8  P(expression) * 255 in the wire order `vocabulary.EXPRESSIONS`
             (happiness, sadness, anger, disgust, fear, surprise); the six
             bytes sum to exactly 255.
6     int8   yaw   (pan ω)   in units of 90/127 degree
7     int8   pitch (tilt φ)  in units of 90/127 degree
8     int8   roll  (swing κ) in units of 90/127 degree
====  =====  ==============================================================

A session with the residual layer (`protocol.residual`, negotiated in the header) appends
k bytes to every frame: ``9 + k`` bytes, the 9 above unchanged.

Signs and rotation order are those of `protocol.pose_convention` (right-handed
rotations about the face frame x = face's left, y = up, z = forward;
R = Ry(yaw) @ Rx(pitch) @ Rz(roll)): yaw > 0 turns the nose toward the face's own
left, pitch > 0 tilts the nose down, roll > 0 tips the head toward its own right
shoulder.

Probabilities.  The encoder normalises its input (each value finite and >= 0,
sum > 0) and quantises with largest-remainder rounding: floor every 255 * p_i,
then give the missing units to the largest remainders, ties going to the lower
index.  The arithmetic is exact (integers built from the floats' exact binary
values), so the result depends on nothing but the input.

Bound (proved here, checked by the tests).  Let x_i = 255 p_i (p normalised to
sum 1), r_i in [0, 1) its fractional part, r_(1) >= ... >= r_(n) the sorted
remainders (n = 6) and
k = sum r_i, an integer with 0 <= k <= n - 1.  Largest remainder rounds up the
values holding r_(1) .. r_(k) and rounds the others down.

* A value rounded up is off by 1 - r_(j) <= 1 - r_(k).  For k = 1,
  1 = sum r <= n r_(1); for k >= 2, k = sum r < (k - 1) + (n - k + 1) r_(k).
  Either way r_(k) >= 1/n, so the error is <= (n - 1)/n.
* A value rounded down is off by r_(j) <= r_(k+1), and k = sum r >= (k + 1) r_(k+1),
  so the error is <= k/(k + 1) <= (n - 1)/n.

Hence, for every input:

    |q_i / 255 - p_i| <= (5/6) / 255 = 1/306,

reached when all six remainders are 1/6 (or all 5/6): x = (43⅙, 43⅙, 42⅙, 42⅙,
42⅙, 42⅙) must gain one unit, and whichever value takes it is off by 5/6 of a
step.  So the issue's "<= 1/510 (half a step) per probability" cannot hold in
general under the sum-to-255 constraint, for any quantiser: a rounding whose
errors are all < 1 step takes floor or ceil of each value with exactly k ceilings,
and putting the ceilings on the k largest remainders minimises the largest error
(exchange argument).  Largest remainder therefore reaches <= 1/510 exactly when
that is possible at all: when #{r_i > 1/2} <= k <= #{r_i >= 1/2}, i.e. when
rounding each value to its nearest integer (either way on an exact half) already
sums to 255.

Angles.  Clamped to [-90, 90] degrees and rounded to the nearest step (halves
away from zero); |decoded - angle| <= 90/254 = 0.354 degrees inside ±90.  The
encoder never produces the byte 0x80 (-128, outside ±127), so the decoder rejects
it: a frame holding it is not one of ours.
"""

from __future__ import annotations

import math
import numbers
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from .errors import LocalProtocolError, RemoteProtocolError
from .residual import Residual
from .vocabulary import EXPRESSIONS

__all__ = [
    "FRAME_SIZE", "PROBABILITY_TOTAL", "PROBABILITY_STEP", "ANGLE_STEP_DEG", "MAX_ANGLE_DEG",
    "Frame", "encode_frame", "decode_frame", "quantize_probabilities", "quantize_angle", "describe_layout",
]

FRAME_SIZE = 9
PROBABILITY_TOTAL = 255
PROBABILITY_STEP = 1 / PROBABILITY_TOTAL
MAX_ANGLE_DEG = 90.0
_MAX_ANGLE_UNITS = 127
ANGLE_STEP_DEG = MAX_ANGLE_DEG / _MAX_ANGLE_UNITS
_N = len(EXPRESSIONS)
_POSE = struct.Struct("<3b")
_ANGLE_NAMES = ("yaw", "pitch", "roll")


@dataclass(frozen=True)
class Frame:
    """One decoded (or to-be-encoded) frame.

    probabilities: six floats >= 0 in `vocabulary.EXPRESSIONS` order; a decoded
        frame holds multiples of 1/255 that sum to 1, one built to be encoded may
        hold any weights (encoding normalises them).
    yaw, pitch, roll: degrees, sign convention of `protocol.pose_convention`.
    residual: the residual layer's bytes of this frame, or None in a 9-byte session.
    """

    probabilities: tuple[float, ...]
    yaw: float
    pitch: float
    roll: float
    residual: Residual | None = None

    def __post_init__(self) -> None:
        probabilities = tuple(_finite(p, "probability") for p in _checked_length(self.probabilities))
        if any(p < 0 for p in probabilities):
            raise LocalProtocolError(f"probabilities must be >= 0, got {probabilities}")
        object.__setattr__(self, "probabilities", probabilities)
        for name in _ANGLE_NAMES:
            object.__setattr__(self, name, _finite(getattr(self, name), name))
        if self.residual is not None and not isinstance(self.residual, Residual):
            raise LocalProtocolError(f"residual must be a protocol.residual.Residual or None, got {self.residual!r}")

    def encode(self) -> bytes:
        """The wire bytes of this frame: the 9 of `encode_frame`, then the residual's k, if any."""
        nine = encode_frame(self.probabilities, self.yaw, self.pitch, self.roll)
        return nine if self.residual is None else nine + self.residual.encode()

    def as_dict(self) -> dict[str, float]:
        """{expression name: probability}."""
        return dict(zip(EXPRESSIONS, self.probabilities))

    @property
    def most_likely(self) -> str:
        """Name of the most probable expression (first one on a tie)."""
        return EXPRESSIONS[max(range(_N), key=lambda i: (self.probabilities[i], -i))]


def _checked_length(values: Sequence[object]) -> Sequence[object]:
    try:
        n = len(values)  # type: ignore[arg-type]
    except TypeError:
        raise LocalProtocolError(f"probabilities must be a sequence of {_N} numbers, got {type(values).__name__}") from None
    if n != _N:
        raise LocalProtocolError(f"a frame carries {_N} probabilities ({', '.join(EXPRESSIONS)}), got {n}")
    return values


def _finite(value: object, name: str) -> float:
    if not isinstance(value, numbers.Real):
        raise LocalProtocolError(f"{name} must be a real number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise LocalProtocolError(f"{name} must be finite, got {value}")
    return value


def quantize_probabilities(probabilities: Sequence[float]) -> tuple[int, ...]:
    """Six uint8 values that sum to exactly 255 (largest remainder, ties to lower index).

    The input is normalised first; each value must be finite and >= 0 and their sum
    > 0, else `LocalProtocolError`.
    """
    values = [_finite(p, "probability") for p in _checked_length(probabilities)]
    if any(v < 0 for v in values):
        raise LocalProtocolError(f"probabilities must be >= 0, got {values}")
    # Exact rational arithmetic on the floats' binary values: a float is n / 2**e,
    # so all six share the denominator max(2**e) and the sum is an exact integer.
    ratios = [v.as_integer_ratio() for v in values]
    common = max(d for _, d in ratios)
    numerators = [n * (common // d) for n, d in ratios]
    total = sum(numerators)
    if total == 0:
        raise LocalProtocolError("probabilities sum to 0; nothing to normalise")
    scaled = [PROBABILITY_TOTAL * n for n in numerators]
    quanta = [s // total for s in scaled]
    remainders = [s % total for s in scaled]
    missing = PROBABILITY_TOTAL - sum(quanta)  # == sum of fractional parts, 0..5
    for i in sorted(range(_N), key=lambda i: (-remainders[i], i))[:missing]:
        quanta[i] += 1
    return tuple(quanta)


def quantize_angle(degrees: float, name: str = "angle") -> int:
    """The int8 step count of an angle: clamped to ±90°, nearest step, halves away from 0."""
    value = _finite(degrees, name)
    units = min(MAX_ANGLE_DEG, abs(value)) * _MAX_ANGLE_UNITS / MAX_ANGLE_DEG
    steps = min(_MAX_ANGLE_UNITS, math.floor(units + 0.5))
    return -steps if value < 0 else steps


def encode_frame(probabilities: Sequence[float], yaw: float, pitch: float, roll: float) -> bytes:
    """The 9 wire bytes for six probabilities (any positive scale) and a pose in degrees."""
    pose = [quantize_angle(a, n) for a, n in zip((yaw, pitch, roll), _ANGLE_NAMES)]
    return bytes(quantize_probabilities(probabilities)) + _POSE.pack(*pose)


def decode_frame(data: bytes | bytearray | memoryview, offset: int = 0, *, stream_offset: int | None = None,
                 residual: tuple[int, int] | None = None) -> Frame:
    """Parse the frame at ``data[offset:offset + 9]`` (``+ k`` with ``residual`` = (layout, k),
    the session header's `SessionHeader.residual`).

    ``stream_offset`` (default: ``offset``) is where that frame starts in the whole
    stream; errors name it.  Raises `RemoteProtocolError` if fewer than 9 (9 + k) bytes are
    there, if bytes 0-5 do not sum to 255, if an angle byte is 0x80, or if k is not the size
    of a layout this code knows (any residual byte is a valid code).
    """
    where = offset if stream_offset is None else stream_offset
    size = FRAME_SIZE + (residual[1] if residual else 0)
    chunk = bytes(data[offset:offset + size])
    if len(chunk) < size:
        raise RemoteProtocolError(where, f"frame needs {size} bytes, got {len(chunk)}")
    total = sum(chunk[:_N])
    if total != PROBABILITY_TOTAL:
        raise RemoteProtocolError(where, f"frame bytes sum to {total}, expected {PROBABILITY_TOTAL}")
    angles = _POSE.unpack_from(chunk, _N)
    for i, (steps, name) in enumerate(zip(angles, _ANGLE_NAMES)):
        if steps == -128:
            raise RemoteProtocolError(where + _N + i, f"{name} byte is 0x80 (-128), outside the encoder's ±127")
    extra = None
    if residual:
        try:
            extra = Residual(residual[0], chunk[FRAME_SIZE:])
        except LocalProtocolError as exc:  # the header's k disagrees with its known layout's size
            raise RemoteProtocolError(where + FRAME_SIZE, f"residual: {exc}") from None
    # Multiply before dividing so ±127 decodes to exactly ±90.0.
    return Frame(
        probabilities=tuple(b / PROBABILITY_TOTAL for b in chunk[:_N]),
        yaw=angles[0] * MAX_ANGLE_DEG / _MAX_ANGLE_UNITS,
        pitch=angles[1] * MAX_ANGLE_DEG / _MAX_ANGLE_UNITS,
        roll=angles[2] * MAX_ANGLE_DEG / _MAX_ANGLE_UNITS,
        residual=extra,
    )


def describe_layout() -> dict:
    """The frame layout as plain numbers (JSON-able), for a decoder written in another language
    (the browser viewer): ``decode_frame`` is exactly this, angle = steps * max_deg / max_steps."""
    return {
        "size": FRAME_SIZE,
        "probabilities": {"offset": 0, "count": _N, "type": "uint8", "total": PROBABILITY_TOTAL},
        "angles": {"offset": _N, "names": list(_ANGLE_NAMES), "type": "int8", "max_deg": MAX_ANGLE_DEG,
                   "max_steps": _MAX_ANGLE_UNITS, "invalid": -128},
    }
