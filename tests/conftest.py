"""Fixtures shared by the model tests (tests/model: inference; tests/lab/model: learning)."""

import numpy as np
import pytest

from protocol.model import load_default_model


@pytest.fixture(scope="session")
def model():
    return load_default_model()


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
