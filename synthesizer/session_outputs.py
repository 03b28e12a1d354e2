"""What a render worker is told when a session opens, and how a session's rendering or outputs fail.

Apart from `engine` so that the server, which sends these to its render workers, never
imports the renderer itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class OutputSpec:
    """Where one session's frames go (what a render worker is told when a session opens)."""

    mp4: Path
    fps: float
    csv: Path | None = None
    frames_dir: Path | None = None  # one PNG per frame
    keep_images: bool = False  # hand every image back (the live preview wants them)
    arkit: Path | None = None  # ARKit blendshape CSV (`synthesizer.arkit`)
    vmc: tuple[str, int] | None = None  # send each frame to this VMC receiver (`synthesizer.vmc`)


class SessionFailed(RuntimeError):
    """This session's rendering or outputs failed; the message says how."""


class SinkError(RuntimeError):
    """An output could not be opened or written."""
