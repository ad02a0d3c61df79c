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
