"""Helpers shared by the benchmark scripts: device name and a timing loop that excludes compilation."""

import time

import jax


def device_name() -> str:
    dev = jax.devices()[0]
    return f"{dev.platform}:{getattr(dev, 'device_kind', dev.platform)}"


def time_compiled(fn, *args, repeats: int = 3) -> float:
    """Best wall time (s) of `fn(*args)` over `repeats` runs, after one warm-up run that compiles it."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best
