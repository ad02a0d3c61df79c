"""mjx-debris: safe debris capture with a free-floating space manipulator, trained with TD3 in MJX."""

import os

# jax 0.10's XLA CPU fusion emitters make mjx.step of the 7-link model ~800x slower (GUIDE.md section 5).
# XLA reads XLA_FLAGS once, when the first backend starts, so this must run before any jax computation.
CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"


def _append_xla_flag(flag: str) -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    name = flag.split("=")[0]
    if name not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {flag}".strip()


_append_xla_flag(CPU_FLAG)


def _warn_if_too_late() -> None:
    import warnings

    from jax._src import xla_bridge

    started = getattr(xla_bridge, "backends_are_initialized", lambda: False)()
    if started and "--xla_cpu_use_fusion_emitters=false" in os.environ["XLA_FLAGS"]:
        warnings.warn("mjx_debris was imported after JAX started a backend, so XLA_FLAGS "
                      f"{CPU_FLAG} is not in effect: on CPU, mjx.step will be ~800x slower. "
                      "Import mjx_debris before running any JAX computation.", stacklevel=3)


_warn_if_too_late()
