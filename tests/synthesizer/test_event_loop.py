"""The server's event loop (`synthesizer.event_loop`): the kind asked for, uvloop by default where installed."""

from __future__ import annotations

import asyncio

import pytest

from synthesizer import event_loop


async def _loop_module() -> str:
    return type(asyncio.get_running_loop()).__module__


def test_each_kind_runs_on_its_own_loop():
    pytest.importorskip("uvloop")
    assert event_loop.run(_loop_module(), "uvloop").startswith("uvloop")
    assert event_loop.run(_loop_module(), "asyncio").startswith("asyncio")


def _without_uvloop(monkeypatch) -> None:
    """``import uvloop`` fails from here on, as on a machine without it."""
    import builtins
    real_import = builtins.__import__

    def without_uvloop(name, *args, **kwargs):
        if name == "uvloop":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without_uvloop)


def test_the_default_is_uvloop_where_it_is_installed(monkeypatch):
    pytest.importorskip("uvloop")
    assert event_loop.default_loop() == "uvloop"
    _without_uvloop(monkeypatch)
    assert event_loop.default_loop() == "asyncio"
    assert event_loop.run(_loop_module()).startswith("asyncio")


def test_serve_refuses_uvloop_by_name_where_it_is_not_installed(monkeypatch):
    import argparse

    from synthesizer.__main__ import _event_loop
    _without_uvloop(monkeypatch)
    with pytest.raises(argparse.ArgumentTypeError, match="uvloop is not installed here"):
        _event_loop("uvloop")
    assert _event_loop("asyncio") == "asyncio"


def test_an_unknown_kind_is_refused_by_name():
    with pytest.raises(ValueError, match="unknown event loop 'tokio'"):
        event_loop.loop_factory("tokio")


@pytest.mark.parametrize("environment, expected", [(None, "uvloop"), ("asyncio", "asyncio")])
def test_serve_runs_on_the_default_loop_unless_told(monkeypatch, tmp_path, environment, expected):
    import synthesizer.__main__ as cli
    pytest.importorskip("uvloop")
    if environment is None:
        monkeypatch.delenv("NINEBYTE_EVENT_LOOP", raising=False)
    else:
        monkeypatch.setenv("NINEBYTE_EVENT_LOOP", environment)
    seen = []

    async def serve(args):
        seen.append(await _loop_module())
        return 0

    monkeypatch.setattr(cli, "_serve", serve)
    assert cli.main(["serve", "--out", str(tmp_path)]) == 0
    assert seen[0].startswith(expected)
