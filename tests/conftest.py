"""Shared setup: fast XLA compiles and one compiled model per test session (compiles dominate on 2 cores)."""

import os
import pathlib

# The suite is compile-bound: less LLVM optimisation halves XLA's CPU compile time for the same programs
# (results agree to ~1e-7). Set before JAX starts; subprocesses started by tests inherit it.
FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {FAST_COMPILE}".strip()

import mjx_debris  # noqa: E402,F401  (sets the XLA CPU flag before JAX starts)
import jax  # noqa: E402
import pytest  # noqa: E402

from mjx_debris import model  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent


# Files by their time in the suite on the 2-core CPU, slowest first (`pytest --durations`); the rest follow in
# collection order. With `--dist loadfile --no-loadscope-reorder`, each xdist worker takes the next file when it
# is free, so starting with the longest ones leaves the two workers finishing together.
SLOWEST_FILES_FIRST = ("test_run.py", "test_controller.py", "test_learning.py", "test_env.py", "test_sharding.py",
                       "test_robustness.py", "test_demonstrations.py")


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(SLOWEST_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture(scope="session")
def robot():
    return model.load()


@pytest.fixture(scope="session")
def optimized():
    """compiler_options that give one program XLA's usual optimisation back (undoing FAST_COMPILE), for the few
    programs that run longer than they compile."""
    return {"xla_backend_optimization_level": 2, "xla_llvm_disable_expensive_passes": False}


def committed(tree):
    """The arrays placed on the default device. jit keys its cache on whether its inputs are committed, and a
    call's outputs are: uncommitted first inputs would compile a function a second time, at its second call."""
    return jax.device_put(tree, jax.devices()[0])


def jit_committed(fn, **jit_options):
    """jax.jit(fn), its inputs committed first: one program whatever made them; .compiles() counts the programs,
    .lower(*args) lowers the program a call made, from its cached trace."""
    compiled = jax.jit(fn, **jit_options)
    call = lambda *args: compiled(*committed(args))  # noqa: E731
    call.compiles = compiled._cache_size
    call.lower = lambda *args: compiled.lower(*committed(args))
    return call
