"""The system under test as the probes run it: a ``python -m synthesizer serve`` process on
loopback (`lab.serve_process`) at the probes' small frame size, the frames they send it (their
sessions open and keep pace through `lab.session_client`) and what they read back from its files."""

from __future__ import annotations

from pathlib import Path

from protocol.frame import encode_frame

from lab.serve_process import ServeProcess

SIZE = "160x120"  # small frames: the probes measure the server, not the renderer


def start_server(out: Path, *flags: str, **options) -> ServeProcess:
    """A server in ``out`` rendering the probes' small frames (`ServeProcess.start`'s options)."""
    return ServeProcess.start(out, *flags, size=SIZE, **options)


def fingerprint() -> bytes:
    from synthesizer.default_model import default_fingerprint
    return default_fingerprint()


# ---------------------------------------------------------------------------- what is sent and kept

def frame_bytes(i: int) -> bytes:
    t = (i % 60) / 59
    return encode_frame([t, 0, 0, 0, 0, 1 - t], yaw=(i % 40) - 20, pitch=0.0, roll=0.0)


def playable_frames(path: Path) -> int:
    """Frames a player can decode from a video file, up to the first undecodable one (0 if the
    file does not open: no index, empty, missing).  OpenCV's FFmpeg reads it, as a player would."""
    import cv2
    capture = cv2.VideoCapture(str(path))
    count = 0
    try:
        while capture.isOpened():
            ok, _ = capture.read()
            if not ok:
                break
            count += 1
    finally:
        capture.release()
    return count


def session_files(sessions: Path) -> tuple[Path | None, Path | None]:
    """The (video, FAP CSV) of the one session in a sessions folder (None where absent)."""
    videos = [p for p in sorted(sessions.glob("*")) if p.suffix in (".mp4", ".mkv", ".webm", ".mov")]
    csvs = sorted(sessions.glob("*.faps.csv"))
    return (videos[0] if videos else None), (csvs[0] if csvs else None)
