"""mjx-debris: safe debris capture with a free-floating space manipulator, trained with TD3 in MJX."""

import importlib.metadata
import os

# jax 0.10's XLA CPU fusion emitters make mjx.step of the 7-link model ~800x slower (GUIDE.md section 5).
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
