"""Hard stops of ``python -m synthesizer serve``: the session's video stays playable, no render
worker outlives its server (kill -9, SIGTERM to the process group, a full disk)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from synth_helpers import frames, open_session, video_frame_count, wait_for

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def _children(pid: int) -> set[int]:
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found.update(int(c) for c in (task / "children").read_text().split())
        except OSError:
            pass
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] not in "ZX"
    except (OSError, IndexError):
        return False


def _serve(out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "synthesizer", "serve", "--listen", "127.0.0.1:0", "--out",
                             str(out), "--size", "160x120", "--render-workers", "1"],
                            cwd=PROJECT_ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            start_new_session=True)  # its own process group, as a service's


def _live_session(proc, out: Path, fingerprint, n: int):
    match = re.search(r"listening on 127\.0\.0\.1:(\d+)", proc.stdout.readline())
    assert match
    sock, _ = open_session(int(match.group(1)), fingerprint, name="hard")
    sock.sendall(b"".join(frames(n)))
    assert wait_for(lambda: [sum(1 for _ in open(p)) for p in out.glob("*.faps.csv")] == [n + 1], 60)
    return sock


@pytest.mark.parametrize("how", ["kill -9 of the server", "SIGTERM to the group", "kill -9 of the group"])
def test_a_hard_stop_leaves_the_video_playable_to_its_last_frame(tmp_path, fingerprint, how):
    out = tmp_path / "out"
    proc = _serve(out)
    sock = None
    try:
        sock = _live_session(proc, out, fingerprint, 6)
        workers = _children(proc.pid)
        assert workers, "the server has no render worker"
        if how == "kill -9 of the server":
            os.kill(proc.pid, signal.SIGKILL)
        elif how == "SIGTERM to the group":
            os.killpg(proc.pid, signal.SIGTERM)  # how systemd stops a service
        else:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(60)
        assert wait_for(lambda: not any(_alive(w) for w in workers), 30), "a render worker outlived its server"
    finally:
        if proc.poll() is None:
            proc.kill()
        if sock is not None:
            sock.close()
    if how == "SIGTERM to the group":
        assert proc.returncode == 0
    playable = video_frame_count(next(out.glob("*-hard.mp4")))
    if how == "kill -9 of the group":
        # the worker died too, with no chance to finish the file: the fragments written play; the
        # last frame's fragment goes out with the next frame (its duration is known only then)
        assert playable >= 5
    else:  # the worker saw its server go (or was told to stop) and finished the video
        assert playable == 6


@pytest.fixture
def small_disk(tmp_path):
    """A 256 KiB tmpfs (root only; skipped where mounting is not allowed)."""
    mount = tmp_path / "small"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {done.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def test_a_full_disk_ends_the_session_with_a_playable_video(small_disk, fingerprint):
    from synthesizer.server import run_in_thread
    port, stop = run_in_thread(small_disk, port=0, width=640, height=480, workers="thread", render_workers=1)
    try:
        sock, _ = open_session(port, fingerprint, name="full")
        batch = b"".join(frames(40, yaw_step=1.5))
        try:
            for _ in range(50):  # far more than 256 KiB of video
                sock.sendall(batch)
                if stop.server.results:
                    break
        except OSError:
            pass  # the server ended the session and hung up
        assert wait_for(lambda: stop.server.results, 60)
        r = stop.server.results[0]
        assert not r.ok and "No space left" in r.reason, r.reason
        playable = video_frame_count(r.mp4)
        assert r.frames > 10 and r.frames - 2 <= playable <= r.frames, (playable, r.frames)
        sock.close()
    finally:
        stop()
