"""Helpers shared by the benchmark scripts: device name, compiling many functions at once, a timing loop that
excludes compilation, and the device lock that lets several benchmark processes compile at once but time alone."""

import concurrent.futures
import contextlib
import fcntl
import os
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


def compile_all(jobs: dict) -> dict:
    """{name: (jitted fn, args)} -> {name: compiled fn}: traced one after the other (tracing holds the GIL), then
    compiled in parallel threads, since each XLA compile of the env takes minutes on one core."""
    lowered = {name: fn.lower(*args) for name, (fn, args) in jobs.items()}
    with concurrent.futures.ThreadPoolExecutor(len(lowered)) as pool:
        futures = {name: pool.submit(low.compile) for name, low in lowered.items()}
        return {name: f.result() for name, f in futures.items()}


@contextlib.contextmanager
def device_turn():
    """Holds the file lock named by $BENCH_DEVICE_LOCK, if set, for the block: benchmark processes started together
    (`benchmarks/parallel.sh`) compile side by side on the host but run their timed work on the device one at a time."""
    path = os.environ.get("BENCH_DEVICE_LOCK")
    if not path:
        yield
        return
    with open(path, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def spread_episodes(state, episode_steps: int):
    """A batch of fresh env states (env.reset) with their episode lengths spread over 0 .. episode_steps - 1, so that
    batch / episode_steps envs finish at every step, as in a long run whose episodes ended at different times."""
    return state.replace(episode_length=jax.numpy.arange(state.episode_length.shape[0], dtype=jax.numpy.int32)
                         % episode_steps)
