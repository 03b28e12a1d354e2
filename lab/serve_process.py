"""``python -m synthesizer serve`` as a user runs it, a child process on loopback that the benches
and the reliability probes start, stop and measure from outside (/proc).

It leads its own process group, as a service manager starts it: its render workers are in that
group, so the whole server's memory, open files and processes are read from the group, and
nothing is left running after `stop`.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from protocol.asset_dir import PROJECT_ROOT

GONE_WITHIN_S = 5.0  # s: how long `stop` waits for the killed group to be gone


@dataclass
class ServeProcess:
    """A running ``synthesizer serve``; it leads its own process group (as a service would)."""

    proc: subprocess.Popen
    port: int
    out: Path
    sessions: Path
    log: Path

    @classmethod
    def start(cls, out: Path, *flags: str, size: str = "160x120", sessions: Path | None = None,
              timeout: float = 120.0, preexec=None) -> "ServeProcess":
        """Start one in ``out`` rendering ``size`` frames (sessions in ``sessions``, default
        out/sessions; its stderr in out/server.log); at its stop it writes out/stats.json (every
        session's frames, rate, reason and largest frame gap)."""
        out.mkdir(parents=True, exist_ok=True)
        log, stats = out / "server.log", out / "stats.json"
        sessions = sessions or out / "sessions"
        cmd = [sys.executable, "-m", "synthesizer", "serve", "--listen", "127.0.0.1:0", "--out", str(sessions),
               "--size", size, "--stats-json", str(stats), *flags]
        env = dict(os.environ, PYTHONPATH=str(PROJECT_ROOT))

        def setup() -> None:
            os.setsid()  # its own process group, as a service manager starts it
            if preexec is not None:
                preexec()

        with open(log, "w") as stderr:  # the child keeps its own copy of the file
            proc = subprocess.Popen(cmd, cwd=PROJECT_ROOT, env=env, stdout=subprocess.PIPE, text=True,
                                    stderr=stderr, preexec_fn=setup)
        line = _readline(proc, timeout)
        match = re.search(r"listening on [^ ]*:(\d+)", line or "")
        if not match:
            proc.kill()
            raise RuntimeError(f"the server did not start: {line!r}; see {log}")
        threading.Thread(target=proc.stdout.read, daemon=True).start()  # never let its stdout fill up
        return cls(proc, int(match.group(1)), out, sessions, log)

    def rendered(self, name: str) -> int:
        """Frames of session ``name`` rendered and written so far (rows of its FAP CSV)."""
        return csv_rows(next(iter(sorted(self.sessions.glob(f"*-{name}.faps.csv"))), None))

    def stats(self) -> dict | None:
        """What the stopped server wrote of its sessions (None if it wrote nothing readable)."""
        try:
            return json.loads((self.out / "stats.json").read_text())
        except (OSError, ValueError):
            return None

    def session_stats(self, name: str) -> dict | None:
        """What the stopped server said of session ``name`` (frames, reason, max_gap_ms)."""
        stats = self.stats() or {}
        return next((s for s in stats.get("sessions", []) if s["session"].endswith(f"-{name}")), None)

    def group(self) -> list[int]:
        """Every live process of the server's group (the server and its render processes)."""
        return processes_in_group(self.proc.pid)

    def memory_mib(self) -> float:
        """Proportional set size of the whole group, MiB (shared pages counted once overall)."""
        return sum(_pss_kib(pid) for pid in self.group()) / 1024

    def open_fds(self) -> int:
        return sum(_fd_count(pid) for pid in self.group())

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 60.0) -> int | None:
        """Signal it (SIGTERM as a service manager does, SIGINT as Ctrl-C), wait up to ``timeout``,
        then kill it; whatever is left of its group is killed too, and waited for (a process
        outliving the server by a moment, the render workers' fork server, is gone on return).
        Its exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        kill_group(self.proc.pid)
        wait_gone(self.proc.pid, GONE_WITHIN_S)
        return self.proc.returncode


def wait_gone(pgid: int, timeout: float) -> float:
    """Wait up to ``timeout`` s for every process of the group to be gone; the seconds waited."""
    t0 = time.monotonic()
    while processes_in_group(pgid) and time.monotonic() - t0 < timeout:
        time.sleep(0.01)
    return time.monotonic() - t0


def _readline(proc: subprocess.Popen, timeout: float) -> str | None:
    box: list[str] = []
    reader = threading.Thread(target=lambda: box.append(proc.stdout.readline()), daemon=True)
    reader.start()
    reader.join(timeout)
    return box[0] if box else None


def processes_in_group(pgid: int) -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":
                pids.append(int(entry))
    return pids


def kill_group(pgid: int) -> None:
    """Whatever is left of a group (the probes never leave processes behind)."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _pss_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _fd_count(pid: int) -> int:
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return 0


def csv_rows(path: Path | None) -> int:
    """Data rows of a FAP CSV (frames rendered and written), 0 if absent."""
    if path is None or not path.is_file():
        return 0
    with open(path, "rb") as f:
        return max(0, sum(1 for line in f if line.endswith(b"\n")) - 1)
