"""The CPU fusion-emitter flag is in XLA_FLAGS before JAX starts, and the user's own flags survive."""

import os
import subprocess
import sys

import mjx_debris

SCRIPT = """
import os
import mjx_debris
from jax._src import xla_bridge
assert not xla_bridge.backends_are_initialized(), "import mjx_debris must not start a backend"
print("FLAGS=" + os.environ["XLA_FLAGS"])
from mjx_debris import config, env, training
import jax
print("DEVICES=" + str(len(jax.devices("cpu"))))
"""


def run(xla_flags):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    env["JAX_PLATFORMS"] = "cpu"
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
    assert [line.split("=")[0] for line in out.stdout.splitlines()] == ["FLAGS", "DEVICES"], out.stdout  # no Warp
    lines = dict(line.split("=", 1) for line in out.stdout.splitlines())
    return lines["FLAGS"], lines.get("DEVICES")


def test_flag_appended_before_backend_start_and_user_flags_kept():
    flags, n_devices = run("--xla_force_host_platform_device_count=3")
    assert flags == f"--xla_force_host_platform_device_count=3 {mjx_debris.CPU_FLAG}"
    assert n_devices == "3"  # the combined string was parsed when the backend started


def test_flag_set_without_user_flags():
    flags, _ = run(None)
    assert flags == mjx_debris.CPU_FLAG


def test_user_choice_of_the_same_flag_wins():
    flags, _ = run("--xla_cpu_use_fusion_emitters=true")
    assert flags == "--xla_cpu_use_fusion_emitters=true"


def test_flag_only_for_jaxlib_0_10():
    """jaxlib 0.11's XLA aborts on the flag (seen on the GPU image), so it is set for 0.10 only."""
    assert mjx_debris.needs_cpu_flag("0.10.2")
    assert not mjx_debris.needs_cpu_flag("0.11.2") and not mjx_debris.needs_cpu_flag("")
