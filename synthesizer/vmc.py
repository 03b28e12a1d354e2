"""A VMC-protocol sender: each rendered frame's face to a VMC receiver (VSeeFace, VNyan, Warudo ...).

VMC is OSC over UDP (python-osc writes the messages).  Per frame, one OSC bundle:
``/VMC/Ext/OK 1`` (an avatar is loaded), ``/VMC/Ext/T <seconds>``, the head bone
(``/VMC/Ext/Bone/Pos "Head" 0 0 0 qx qy qz qw``), each ARKit blendshape of
`synthesizer.arkit` by its name (``/VMC/Ext/Blend/Val <name> <0..1>``: the "perfect sync"
names), then ``/VMC/Ext/Blend/Apply``.

Rotations: VMC speaks Unity's left-handed frame (x the avatar's right, y up, z forward); the
face frame here is right-handed with x the face's own left, so the head's R = Ry Rx Rz
(`protocol.pose_convention`) is mirrored in x: quaternion (x, y, z, w) -> (x, -y, -z, w).
UDP: a receiver that is not there loses the frames, never the session.
"""

from __future__ import annotations

import math
import time

from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.udp_client import SimpleUDPClient

from protocol.pose_convention import rotation_matrix

from .arkit import SHAPES, ArkitMapping


def quaternion(r) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a 3x3 rotation matrix (rows), w >= 0 (Shepperd: from its largest diagonal term)."""
    (a, b, c), (d, e, f), (g, h, i) = r
    trace = a + e + i
    if trace > 0:
        s = 2 * math.sqrt(1 + trace)
        q = ((h - f) / s, (c - g) / s, (d - b) / s, s / 4)
    elif a >= e and a >= i:
        s = 2 * math.sqrt(1 + a - e - i)
        q = (s / 4, (b + d) / s, (c + g) / s, (h - f) / s)
    elif e >= i:
        s = 2 * math.sqrt(1 - a + e - i)
        q = ((b + d) / s, s / 4, (f + h) / s, (c - g) / s)
    else:
        s = 2 * math.sqrt(1 - a - e + i)
        q = ((c + g) / s, (f + h) / s, s / 4, (d - b) / s)
    return q if q[3] >= 0 else tuple(-v for v in q)  # type: ignore[return-value]


def head_rotation_unity(yaw: float, pitch: float, roll: float) -> tuple[float, float, float, float]:
    """The head's rotation as a Unity quaternion (x, y, z, w) (see the module docstring)."""
    x, y, z, w = quaternion(rotation_matrix(yaw, pitch, roll))
    return x, -y, -z, w


def _message(address: str, *args):
    builder = OscMessageBuilder(address=address)
    for arg in args:
        builder.add_arg(arg)
    return builder.build()


class VmcSink:
    """A sink (`synthesizer.sinks`): one VMC bundle per rendered frame to host:port."""

    def __init__(self, host: str, port: int, mapping: ArkitMapping):
        self.client = SimpleUDPClient(host, port)
        self.mapping = mapping
        self._start = time.monotonic()
        self.sent = 0

    def write(self, index: int, frame, rendered) -> None:
        bundle = OscBundleBuilder(IMMEDIATELY)
        bundle.add_content(_message("/VMC/Ext/OK", 1))
        bundle.add_content(_message("/VMC/Ext/T", float(time.monotonic() - self._start)))
        q = head_rotation_unity(frame.yaw, frame.pitch, frame.roll)
        bundle.add_content(_message("/VMC/Ext/Bone/Pos", "Head", 0.0, 0.0, 0.0, *map(float, q)))
        for name, weight in zip(SHAPES, self.mapping(rendered.fap_values)):
            bundle.add_content(_message("/VMC/Ext/Blend/Val", name, float(weight)))
        bundle.add_content(_message("/VMC/Ext/Blend/Apply"))
        try:
            self.client.send(bundle.build())
            self.sent += 1
        except OSError:  # no route, a full buffer: a lost datagram, as UDP always may lose one
            pass

    def close(self) -> None:
        self.client.close()
