"""mjx-debris: safe debris capture with a free-floating space manipulator, trained with TD3 in MJX."""

import importlib.metadata
import os

# jax 0.10's XLA CPU fusion emitters make mjx.step of the 7-link model ~800x slower (README, "Install").
# XLA reads XLA_FLAGS once, when the first backend starts, so this must run before any jax computation.
# Later XLA releases (jaxlib 0.11) no longer know the flag and abort on it, so it is set for jaxlib 0.10 only.
CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"
FLAG_JAXLIB = "0.10."


def _append_xla_flag(flag: str) -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    name = flag.split("=")[0]
    if name not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {flag}".strip()


def _jaxlib_version() -> str:
    try:
        return importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return ""


def needs_cpu_flag(jaxlib_version: str) -> bool:
    return jaxlib_version.startswith(FLAG_JAXLIB)


if needs_cpu_flag(_jaxlib_version()):
    _append_xla_flag(CPU_FLAG)


def _warn_if_too_late() -> None:
    import warnings

    from jax._src import xla_bridge

    started = getattr(xla_bridge, "backends_are_initialized", lambda: False)()
    if started and CPU_FLAG in os.environ.get("XLA_FLAGS", ""):
        warnings.warn("mjx_debris was imported after JAX started a backend, so XLA_FLAGS "
                      f"{CPU_FLAG} is not in effect: on CPU, mjx.step will be ~800x slower. "
                      "Import mjx_debris before running any JAX computation.", stacklevel=3)


_warn_if_too_late()


def load_policy(run_dir, step: int | None = None, seed: int = 0):
    """A trained policy of a train.py run: `action = policy(obs_c)` (task 1) or `policy(obs_c, obs_o)` (task 2);
    `mjx_debris.evaluate.evaluate(run_dir)` runs the evaluator (eval.py's report) from Python."""
    from mjx_debris import evaluate

    return evaluate.load_policy(run_dir, step, seed)


def use_compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache (train.py and eval.py call this before compiling), so that a
    resumed run, an eval of its checkpoints or a rerun of the same config loads its compiled functions instead
    of compiling them again. JAX_COMPILATION_CACHE_DIR picks the directory (default: mjx-debris/jax under
    XDG_CACHE_HOME or ~/.cache; it is never pruned, delete it to free the space);
    JAX_ENABLE_COMPILATION_CACHE=false turns it off. Returns the directory in use, None when off."""
    import jax

    if not jax.config.jax_enable_compilation_cache:
        return None
    if jax.config.jax_compilation_cache_dir is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        jax.config.update("jax_compilation_cache_dir", os.path.join(base, "mjx-debris", "jax"))
    return jax.config.jax_compilation_cache_dir
