"""A render worker: one `RenderEngine` (one GL context) serving the sessions assigned to it.

The worker runs `serve`: it takes each session's messages in order, the sessions in turn
(`fair_queue`: a session's burst does not hold up the others), and answers each::

    ("open", sid, OutputSpec)        -> ("opened", sid, error or None)
    ("frame", sid, index, Frame)     -> ("done", sid, index, image or None, error or None)
    ("close", sid)                   -> ("closed", sid, stats)
    ("stop",) or end of input        -> every session still open is closed, then the worker ends

A frame is answered once its sinks have written it, from the engine's writer thread (the
next frame is drawn meanwhile); a session's answers keep its order ("closed" after all
its "done"), those of different sessions may interleave.  While messages are queued, a
frame is read back once the next one is posed (`engine.RenderEngine.submit`); when none is,
at once.

It starts with ("ready", None) once its GL context is made, or ("failed", reason).
In a process (`process_main`, the server's default: moderngl holds the GIL while GL
works, so only processes render in parallel) the messages travel over a pipe; the
worker ignores SIGINT and SIGTERM (the server decides when sessions end and closes
their videos properly) and, when the pipe closes because the server died, it closes
every video it holds and exits: no render worker outlives its server.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable

from .engine import RenderEngine
from .fair_queue import SessionQueue
from .session_outputs import SessionFailed
from .sinks import warm_up_video

log = logging.getLogger(__name__)


def serve(receive: Callable[[], tuple | None], send: Callable[[tuple], None], engine_args: tuple,
          animator=None) -> None:
    """The worker loop: messages from ``receive`` (None: the input ended) until stopped."""
    try:
        engine = RenderEngine(*engine_args, animator=animator)
        engine.warm_up()  # the first session's first frame must not wait for the shaders' compilation
        warm_up_video()  # nor its video for FFmpeg to load
    except Exception as exc:
        send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    lock = threading.Lock()  # answers leave from this thread and from the engine's writer

    def answer(message: tuple) -> None:
        with lock:
            send(message)

    answer(("ready", None))
    inbox = _in_turn(receive)
    try:
        while (message := _next(inbox, engine)) is not None and message[0] != "stop":
            reply = _handle(engine, message, answer)
            if reply is not None:
                answer(reply)
    finally:
        engine.release()  # closes every session still open: their videos stay playable


def _next(inbox: SessionQueue, engine: RenderEngine) -> tuple | None:
    """The next message; the frame in flight is read back first when none is waiting (a frame is held
    back only while the next one is at hand to pose)."""
    if not inbox.has_message():
        engine.flush()
    return inbox.get()


def _in_turn(receive: Callable[[], tuple | None]) -> SessionQueue:
    """``receive`` read ahead by a thread of its own into a `SessionQueue`, the messages are taken from."""
    inbox = SessionQueue()

    def pump() -> None:
        try:
            while (message := receive()) is not None:
                inbox.put(message)
                if message[0] == "stop":
                    return
        finally:
            inbox.end()

    threading.Thread(target=pump, name="render-inbox", daemon=True).start()
    return inbox


def _handle(engine: RenderEngine, message: tuple, answer: Callable[[tuple], None]) -> tuple | None:
    kind, sid = message[0], message[1]
    if kind == "frame":
        return _frame(engine, sid, message[2], message[3], answer)
    if kind == "open":
        try:
            engine.open(sid, message[2])
        except SessionFailed as exc:
            return ("opened", sid, str(exc))
        return ("opened", sid, None)
    if kind == "close":
        return ("closed", sid, engine.close(sid))
    return ("error", sid, f"unknown message {kind!r}")


def _frame(engine: RenderEngine, sid: str, index: int, frame, answer: Callable[[tuple], None]) -> tuple | None:
    """Draw the frame; it is answered once written (None here), or now if it cannot be drawn."""
    try:
        keep = engine.sessions[sid].spec.keep_images if sid in engine.sessions else False
        engine.submit(sid, index, frame,
                      lambda rendered, error: answer(("done", sid, index, rendered.image if keep and error is None
                                                      else None, error)))
    except SessionFailed as exc:
        return ("done", sid, index, None, str(exc))
    except Exception as exc:  # not this session's fault alone: say so, keep serving
        log.exception("%s: rendering frame %d failed", sid, index)
        return ("done", sid, index, None, f"{type(exc).__name__}: {exc}")
    return None


def process_main(conn, engine_args: tuple) -> None:
    """Entry point of a render worker process (forked by the server's fork server; ``conn`` its pipe end)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")

    def receive():
        try:
            return conn.recv()
        except (EOFError, OSError):  # the server is gone
            return None

    def send(message: tuple) -> None:
        try:
            conn.send(message)
        except (BrokenPipeError, OSError):
            pass  # the server is gone; the loop ends at the next receive

    serve(receive, send, engine_args)
