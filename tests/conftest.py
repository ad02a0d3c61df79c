"""Shared fixtures: one compiled model per test session (compiles are slow on 2 cores)."""

import mjx_debris  # noqa: F401  (sets the XLA CPU flag before JAX starts)
import pytest

from mjx_debris import model


@pytest.fixture(scope="session")
def robot():
    return model.load()
