"""The server's event loop: libuv's (uvloop) where it is installed, asyncio's own otherwise.

Why: one loop carries every connection of the server - handshakes, frames read and handed to the
render workers, answers - and under a flood of connections its own work is what a paced session
waits for.  In `make reliability`'s hostile flood (two bursts of 1,000 connections beside a paced
30 fps session) the paced session's largest gap between rendered frames was 126, 112, 115 ms on
asyncio's loop and 67, 84, 72 ms on uvloop's (three pairs alternated, ``python -m
lab.evaluation.reliability --only flood --serve-flag=--event-loop --serve-flag=asyncio`` against
the default; README, "Performance (synthesizer)").  Nothing else changes: the server is written
against asyncio's API, which uvloop implements, and ``--event-loop asyncio`` (or a machine
without uvloop: it has no Windows wheels) runs the same code on asyncio's loop.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine
from typing import Any

LOOPS = ("uvloop", "asyncio")


def default_loop() -> str:
    """uvloop when it can be imported, else asyncio."""
    try:
        import uvloop  # noqa: F401
    except ImportError:
        return "asyncio"
    return "uvloop"


def loop_factory(name: str | None = None) -> Callable[[], asyncio.AbstractEventLoop]:
    """What makes a new loop of the named kind (None: `default_loop`)."""
    name = name or default_loop()
    if name == "uvloop":
        import uvloop

        return uvloop.new_event_loop
    if name == "asyncio":
        return asyncio.new_event_loop
    raise ValueError(f"unknown event loop {name!r}; choose from {', '.join(LOOPS)}")


def run(main: Coroutine[Any, Any, Any], name: str | None = None) -> Any:
    """`asyncio.run` on a loop of the named kind."""
    with asyncio.Runner(loop_factory=loop_factory(name)) as runner:
        return runner.run(main)
