"""Fixtures for the synthesizer tests: the model fingerprint, a live server on 127.0.0.1:0."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def fingerprint() -> bytes:
    from synthesizer.default_model import default_fingerprint
    return default_fingerprint()


@pytest.fixture
def server(tmp_path, request):
    """A running synthesizer (160x120, short timeouts) on its own loop thread; yields (port, stop, out_dir)."""
    from synthesizer.server import run_in_thread
    out = tmp_path / "out"
    port, stop = run_in_thread(out, port=0, width=160, height=120, idle_timeout=1.5, handshake_timeout=1.5,
                               workers=request.param if hasattr(request, "param") else "thread", render_workers=1)
    stopped = {}

    def stop_once():
        if "stats" not in stopped:
            stopped["stats"] = stop()
        return stopped["stats"]

    stop_once.server = stop.server  # type: ignore[attr-defined]
    yield port, stop_once, out
    stop_once()


