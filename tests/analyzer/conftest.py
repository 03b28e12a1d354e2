"""Fixtures for the analyzer tests (helpers live in analyzer_helpers.py)."""

from __future__ import annotations

import pytest

from analyzer_helpers import FrameServer


@pytest.fixture(scope="session")
def model_and_fingerprint():
    from analyzer.pipeline import load_expression_filter

    filt, fingerprint = load_expression_filter()
    return filt.model, fingerprint


@pytest.fixture
def frame_server(model_and_fingerprint):
    servers: list[FrameServer] = []

    def make(**kwargs) -> FrameServer:
        s = FrameServer(model_and_fingerprint[1], **kwargs)
        servers.append(s)
        return s

    yield make
    for s in servers:
        s.close()
