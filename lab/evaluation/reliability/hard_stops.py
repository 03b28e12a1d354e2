"""Hard stops mid-session: is the session's video still playable, and is anything left running?

Each run starts a server, streams a paced 30-fps session and, once about ``frames_before``
frames are rendered, stops it the hard way:
* ``kill -9``: SIGKILL to the server process alone (its render processes must die with it);
* ``SIGTERM to the group``: how systemd stops a service (every process of the group at once);
* ``disk full``: the sessions folder is a small tmpfs (``tmpfs_kib``) that fills mid-session
  (about 200 frames' worth of FAP CSV and video at 160x120; without the right to mount one, a
  per-file size limit, RLIMIT_FSIZE, stands in: said so in the result).
Frames rendered = rows of the session's FAP CSV (written and flushed per frame); playable =
frames PyAV decodes from the session's video.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import threading
import time
from pathlib import Path

from protocol.reply import Accept

from lab.serve_process import ServeProcess, csv_rows, processes_in_group, wait_gone
from lab.session_client import open_session, send_paced

from .processes import (
    fingerprint, frame_bytes, playable_frames, session_files, start_server,
)

MODES = ("kill -9", "SIGTERM to the group", "disk full")
LINGER_S = 10.0  # what still runs this long after its server died has outlived it


def _mount_tmpfs(path: Path, kib: int) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(path)],
                              capture_output=True, text=True)
    except OSError:  # no mount(8) at all
        return False
    return done.returncode == 0


def _umount(path: Path) -> None:
    for _ in range(50):  # a killed process may hold a file there for a moment
        if subprocess.run(["umount", str(path)], capture_output=True).returncode == 0:
            return
        time.sleep(0.1)


def _wait_session_end(server: ServeProcess, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if "ended after" in server.log.read_text(errors="replace"):
            return True
        time.sleep(0.1)
    return False


def _wait_rows(csv_dir: Path, rows: int, timeout: float) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        n = csv_rows(session_files(csv_dir)[1])
        if n >= rows:
            return n
        time.sleep(0.05)
    return csv_rows(session_files(csv_dir)[1])


def _file_size_limit(limit_bytes: int):
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG), not the process
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return apply


def run_hard_stop(out: Path, mode: str, frames_before: int = 90, tmpfs_kib: int = 96) -> dict:
    fp = fingerprint()
    root = out / mode.replace(" ", "_").replace("-", "")
    sessions = root / "sessions"
    how = None
    preexec = None
    if mode == "disk full":
        if _mount_tmpfs(sessions, tmpfs_kib):
            how = f"tmpfs of {tmpfs_kib} KiB"
        else:
            how = f"RLIMIT_FSIZE of {tmpfs_kib} KiB per file (no right to mount a tmpfs)"
            preexec = _file_size_limit(tmpfs_kib * 1024)
    server = start_server(root, sessions=sessions, preexec=preexec)
    try:
        return _stop_mid_session(server, sessions, mode, fp, frames_before, how)
    finally:
        server.stop(signal.SIGKILL)
        if how and how.startswith("tmpfs"):
            _umount(sessions)


def _stop_mid_session(server: ServeProcess, sessions: Path, mode: str, fp: bytes, frames_before: int, how) -> dict:
    time.sleep(1.0)
    sock, reply = open_session(server.port, fp, "hardstop")
    if not isinstance(reply, Accept):
        return {"mode": mode, "error": f"session not accepted: {reply}"}
    stop = threading.Event()
    total = frames_before * 4 if mode == "disk full" else frames_before * 2
    sender = threading.Thread(target=send_paced, args=(sock, frame_bytes, total), kwargs={"stop": stop}, daemon=True)
    sender.start()
    result: dict = {"mode": mode, "how": how}
    if mode == "disk full":
        sender.join(total / 30 + 30)
        sock.close()
        _wait_session_end(server, 30)  # the server ends the session and closes what it can
        result["disk_free_kib"] = os.statvfs(sessions).f_bavail * os.statvfs(sessions).f_frsize // 1024
        result["server_alive"] = server.proc.poll() is None
        # Still serving = it answers a new session (Accept, or a Reject saying the outputs cannot be opened).
        probe, probe_reply = open_session(server.port, fp, "after-full") if result["server_alive"] else (None, None)
        result["answers_after"] = probe_reply is not None
        if probe is not None:
            probe.close()
    else:
        _wait_rows(sessions, frames_before, 60)
        children = [p for p in server.group() if p != server.proc.pid]
        if mode == "kill -9":
            os.kill(server.proc.pid, signal.SIGKILL)
        else:
            os.killpg(server.proc.pid, signal.SIGTERM)
        server.proc.wait(60)
        stop.set()
        waited = wait_gone(server.proc.pid, LINGER_S)  # the workers close their videos, then exit
        result["render_processes_before"] = len(children)
        result["left_running"] = len(processes_in_group(server.proc.pid))
        result["gone_after_s"] = round(waited, 1)
    sock.close()
    video, csv = session_files(sessions)
    result["frames_rendered"] = csv_rows(csv)
    result["frames_playable"] = playable_frames(video) if video is not None else 0
    result["video"] = video.name if video is not None else None
    return result
