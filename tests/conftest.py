"""Shared setup: fast XLA compiles and one compiled model per test session (compiles dominate on 2 cores)."""

import os

# The suite is compile-bound: less LLVM optimisation halves XLA's CPU compile time for the same programs
# (results agree to ~1e-7). Set before JAX starts; subprocesses started by tests inherit it.
FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {FAST_COMPILE}".strip()

import mjx_debris  # noqa: E402,F401  (sets the XLA CPU flag before JAX starts)
import pytest  # noqa: E402

from mjx_debris import model  # noqa: E402


@pytest.fixture(scope="session")
def robot():
    return model.load()
