"""The honest paced session a probe measures the server by, streamed from a process of its own.

Why a process: the probes' other clients (a thousand hostile connections from 32 threads, fifteen
sessions starting at once) are threads of the probe's process, and a paced sender among them
waits for the GIL.  Traced in the flood: the sender's own largest gap between two sends was 76
ms while the server's largest gap between rendered frames was 99 ms, so most of that "stall"
was the client's.  Alone in its process the sender keeps its pace, and it reports its own
largest gap between sends beside the server's figure, so that the one can be read against the
other.
"""

from __future__ import annotations

import multiprocessing
import threading
import time

from protocol.reply import Accept

from lab.session_client import open_session, send_paced

from .processes import frame_bytes

SECONDS_MAX = 600  # the sender stops by itself after this long (a probe that forgot it)


def _send(port: int, fp: bytes, name: str, fps: float, conn) -> None:
    """The child: open the session, tell the parent the reply (or why there is none), stream until told to stop."""
    try:
        sock, reply = open_session(port, fp, name, fps=fps)
    except OSError as exc:  # no server there, or it hung up: the parent hears why, at once
        conn.send(("reply", f"no session: {type(exc).__name__}: {exc}"))
        conn.send(("done", 0, 0.0))
        return
    conn.send(("reply", reply))
    sent, sent_at = 0, []
    if isinstance(reply, Accept):
        stop = threading.Event()
        threading.Thread(target=lambda: (conn.recv(), stop.set()), daemon=True).start()
        sent = send_paced(sock, frame_bytes, int(SECONDS_MAX * fps), fps, stop=stop,
                          on_sent=lambda _: sent_at.append(time.perf_counter()))
    sock.close()
    gaps = [b - a for a, b in zip(sent_at, sent_at[1:])]
    conn.send(("done", sent, 1000.0 * max(gaps, default=0.0)))


class PacedSender:
    """``start()`` opens the session "``name``" at ``fps`` (the server's reply); frames go out on
    schedule until ``stop()``, which returns (frames sent, the sender's largest gap between sends in ms)."""

    def __init__(self, port: int, fp: bytes, name: str = "paced", fps: float = 30.0):
        context = multiprocessing.get_context("spawn")  # not a fork of a process full of threads
        self._conn, child = context.Pipe()
        self._proc = context.Process(target=_send, args=(port, fp, name, fps, child), daemon=True)

    def start(self, timeout: float = 60.0):
        """The server's reply (`Accept`, a `Reject`, None if it hung up), or a line saying why there is none."""
        self._proc.start()
        if not self._conn.poll(timeout):
            self._proc.kill()
            raise TimeoutError("the paced sender did not get a reply")
        try:
            return self._conn.recv()[1]
        except EOFError:
            return f"the paced sender died (exit code {self._proc.exitcode})"

    def stop(self, timeout: float = 30.0) -> tuple[int, float]:
        try:
            self._conn.send("stop")
        except (BrokenPipeError, OSError):
            pass  # it has already ended (not accepted)
        try:
            done = self._conn.recv() if self._conn.poll(timeout) else ("done", 0, float("nan"))
        except EOFError:  # it died
            done = ("done", 0, float("nan"))
        self._proc.join(timeout)
        return done[1], done[2]
