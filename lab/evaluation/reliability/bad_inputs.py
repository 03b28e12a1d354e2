"""Bad input to both programs: does each end in one clean line and a non-zero exit?

Every case runs the real command line in a fresh process.  Clean means: a non-zero exit
status that is not a signal (no segmentation fault, no kill), no traceback, within the time
limit (a server that starts as if fine is not clean), and exactly one line on stderr once the
log lines (timestamped) and argparse's usage lines are set aside.
"""

from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

from protocol.asset_dir import PROJECT_ROOT, asset_path
from protocol.frame import encode_frame
from protocol.header import SessionHeader

_LOG_LINE = re.compile(r"^\d{4}-\d\d-\d\d[ T]\d\d:\d\d:\d\d")
FULL_DISK = "/dev/full"  # a file whose every write fails with ENOSPC, as on a full disk


@dataclass(frozen=True)
class Case:
    name: str
    argv: tuple[str, ...]  # after ``python -m``
    env: tuple[tuple[str, str], ...] = ()


@dataclass
class Outcome:
    case: Case
    returncode: int | None
    error_lines: list[str]
    traceback: bool
    seconds: float

    @property
    def clean(self) -> bool:
        return (self.returncode is not None and self.returncode > 0 and not self.traceback
                and len(self.error_lines) == 1)

    @property
    def verdict(self) -> str:
        if self.returncode is None:
            return "hung (killed at the time limit)"
        if self.returncode < 0:
            return f"killed by signal {-self.returncode}"
        if self.returncode == 0:
            return "exit 0"
        if self.traceback:
            return "traceback"
        if len(self.error_lines) != 1:
            return f"{len(self.error_lines)} error lines"
        return "clean"


def error_lines(stderr: str) -> list[str]:
    """stderr less log lines (and their continuation) and argparse's usage block."""
    lines, in_usage = [], False
    for line in stderr.splitlines():
        if not line.strip():
            in_usage = False
            continue
        if line.startswith("usage:"):
            in_usage = True
            continue
        if in_usage and line.startswith(" "):
            continue
        in_usage = False
        if _LOG_LINE.match(line):
            continue
        lines.append(line)
    return lines


def run_case(case: Case, timeout: float = 60.0) -> Outcome:
    env = dict(os.environ, PYTHONPATH=str(PROJECT_ROOT), **dict(case.env))
    t0 = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, "-m", *case.argv], cwd=PROJECT_ROOT, env=env, capture_output=True,
                              text=True, timeout=timeout, start_new_session=True)
        code, stderr = done.returncode, done.stderr
    except subprocess.TimeoutExpired as exc:
        code = None
        stderr = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else (exc.stderr or "")
    return Outcome(case, code, error_lines(stderr), "Traceback (most recent call last)" in stderr,
                   time.perf_counter() - t0)


def huge_png(path: Path, side: int = 30000) -> Path:
    """A valid grayscale PNG of side x side pixels (a few MB on disk, side^2 bytes decoded),
    written row by row so making it never holds the image."""
    if path.is_file():
        return path
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    tmp = path.with_suffix(".part")
    with open(tmp, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)))
        z = zlib.compressobj(9)
        row = bytes(side + 1)
        data = b"".join(z.compress(row) for _ in range(side)) + z.flush()
        f.write(chunk(b"IDAT", data) + chunk(b"IEND", b""))
    tmp.replace(path)
    return path


def _files(work: Path) -> dict[str, Path]:
    work.mkdir(parents=True, exist_ok=True)
    f = {"missing": work / "nothing.mp4", "text": work / "notes.mp4", "empty": work / "empty.mp4",
         "cut": work / "cut.mp4", "huge": huge_png(work / "huge.png"), "broken_png": work / "broken.png",
         "no_images": work / "no_images", "garbage_nb": work / "garbage.nb", "cut_nb": work / "cut.nb",
         "bad_frame_nb": work / "bad_frame.nb", "existing": work / "existing.nb", "a_file": work / "a_file",
         "short_token": work / "short.token", "good_nb": work / "good.nb"}
    f["text"].write_text("this is not a video\n" * 50)
    f["empty"].write_bytes(b"")
    f["cut"].write_bytes(asset_path("single_face.mp4").read_bytes()[:20000])
    png = asset_path("single_face.jpg")
    import cv2
    ok, buf = cv2.imencode(".png", cv2.imread(str(png)))
    data = bytearray(buf.tobytes())
    data[len(data) // 2:len(data) // 2 + 4000] = os.urandom(4000)
    f["broken_png"].write_bytes(bytes(data))
    f["no_images"].mkdir(exist_ok=True)
    (f["no_images"] / "readme.txt").write_text("x")
    f["garbage_nb"].write_bytes(os.urandom(500))
    header = SessionHeader(30, bytes(32)).encode()
    f["cut_nb"].write_bytes(header[:30])
    good = encode_frame([1, 0, 0, 0, 0, 0], 0, 0, 0)
    f["bad_frame_nb"].write_bytes(header + good * 5 + b"\x01" * 9 + good)
    f["good_nb"].write_bytes(header + good * 10)
    f["existing"].write_bytes(b"")
    f["a_file"].write_text("")
    f["short_token"].write_text("abc\n")
    return f


def cases(work: Path) -> list[Case]:
    f = _files(work)
    clip = str(asset_path("single_face.mp4"))
    a = ("analyzer",)
    s = ("synthesizer",)
    out = str(work / "o")
    serve = (*s, "serve", "--listen", "127.0.0.1:0", "--out", out)
    return [
        Case("analyzer: missing file", (*a, str(f["missing"]))),
        Case("analyzer: text file named .mp4", (*a, str(f["text"]))),
        Case("analyzer: empty .mp4", (*a, str(f["empty"]))),
        Case("analyzer: video cut after 20 kB", (*a, str(f["cut"]), "--max-frames", "30")),
        Case("analyzer: 30000x30000 PNG", (*a, str(f["huge"]))),
        Case("analyzer: PNG with damaged data", (*a, str(f["broken_png"]))),
        Case("analyzer: missing camera /dev/video9", (*a, "/dev/video9")),
        Case("analyzer: --stills on a folder without images", (*a, str(f["no_images"]), "--stills")),
        Case("analyzer: --fps 0", (*a, clip, "--fps", "0")),
        Case("analyzer: --fps -5", (*a, clip, "--fps", "-5")),
        Case("analyzer: --max-frames -3", (*a, clip, "--max-frames", "-3")),
        Case("analyzer: --max-frames 0", (*a, clip, "--max-frames", "0")),
        Case("analyzer: --neutral-frames 0", (*a, clip, "--neutral-frames", "0", "--max-frames", "5")),
        Case("analyzer: --neutral-frames -1", (*a, clip, "--neutral-frames", "-1", "--max-frames", "5")),
        Case("analyzer: --connect nowhere", (*a, clip, "--connect", "nowhere", "--max-frames", "5")),
        Case("analyzer: --connect 127.0.0.1:70000", (*a, clip, "--connect", "127.0.0.1:70000", "--max-frames", "5")),
        Case("analyzer: --record into a missing folder", (*a, clip, "--record", str(work / "no/such/dir/x.nb"),
                                                          "--max-frames", "5")),
        Case("analyzer: --record over a file with --no-overwrite", (*a, clip, "--record", str(f["existing"]),
                                                                     "--no-overwrite", "--max-frames", "5")),
        Case("analyzer: --csv under a plain file", (*a, clip, "--csv", str(f["a_file"] / "x.csv"), "--max-frames", "5")),
        Case("analyzer: --neutral missing file", (*a, clip, "--neutral", str(f["missing"]), "--max-frames", "5")),
        Case("analyzer: --token-file missing", (*a, clip, "--token-file", str(f["missing"]), "--max-frames", "5")),
        Case("analyzer: --token-file too short", (*a, clip, "--token-file", str(f["short_token"]), "--max-frames", "5")),
        Case("analyzer: NINEBYTE_LOG_LEVEL=LOUD", (*a, clip, "--max-frames", "5"), (("NINEBYTE_LOG_LEVEL", "LOUD"),)),
        Case("serve: --idle-timeout -1", (*serve, "--idle-timeout", "-1")),
        Case("serve: --max-sessions 0", (*serve, "--max-sessions", "0")),
        Case("serve: --handshake-timeout 0", (*serve, "--handshake-timeout", "0")),
        Case("serve: --listen 127.0.0.1:99999", (*s, "serve", "--listen", "127.0.0.1:99999", "--out", out)),
        Case("serve: --out under a plain file", (*s, "serve", "--listen", "127.0.0.1:0", "--out", str(f["a_file"] / "o"))),
        Case("serve: --size 0x0", (*serve, "--size", "0x0")),
        Case("serve: --preview 70000", (*serve, "--preview", "70000")),
        Case("serve: --listen 0.0.0.0 without a token", (*s, "serve", "--listen", "0.0.0.0:0", "--out", out)),
        Case("serve: --token-file missing", (*serve, "--token-file", str(f["missing"]))),
        Case("serve: NINEBYTE_IDLE_TIMEOUT=soon", serve, (("NINEBYTE_IDLE_TIMEOUT", "soon"),)),
        Case("replay: missing recording", (*s, "replay", str(f["missing"]), "--out", str(work / "r.mp4"))),
        Case("replay: random bytes", (*s, "replay", str(f["garbage_nb"]), "--out", str(work / "r.mp4"))),
        Case("replay: recording cut inside its header", (*s, "replay", str(f["cut_nb"]), "--out", str(work / "r.mp4"))),
        Case("replay: --out under a plain file", (*s, "replay", str(f["bad_frame_nb"]), "--out", str(f["a_file"] / "r.mp4"))),
        Case("replay: bad bytes after frame 5", (*s, "replay", str(f["bad_frame_nb"]), "--out", str(work / "b.mp4"))),
        Case("inspect: --out under a plain file", (*s, "inspect", "--out", str(f["a_file"] / "pics"))),
        *_full_disk_cases(f["good_nb"], clip),
    ]


def _full_disk_cases(recording: Path, clip: str) -> list[Case]:
    """Each output written to a full disk (`FULL_DISK`; none where the system has no such file)."""
    if not Path(FULL_DISK).exists():
        return []
    return [
        Case("analyzer: --record to a full disk (/dev/full)", ("analyzer", clip, "--record", FULL_DISK, "--max-frames", "5")),
        Case("analyzer: --csv to a full disk (/dev/full)", ("analyzer", clip, "--csv", FULL_DISK, "--max-frames", "5")),
        Case("replay: --out to a full disk (/dev/full)", ("synthesizer", "replay", str(recording), "--out", FULL_DISK)),
        Case("replay: --csv to a full disk (/dev/full)", ("synthesizer", "replay", str(recording), "--out",
                                                          str(recording.with_suffix(".mp4")), "--csv", FULL_DISK)),
    ]


def run_bad_inputs(work: Path, timeout: float = 60.0) -> list[Outcome]:
    try:
        return [run_case(case, timeout) for case in cases(work)]
    finally:
        shutil.rmtree(work / "o", ignore_errors=True)
