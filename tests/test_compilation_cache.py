"""train.py and eval.py keep compiled functions in JAX's persistent cache: where it goes and how to turn it off."""

import os
import subprocess
import sys

CHILD = """
import mjx_debris
print("DIR=" + str(mjx_debris.use_compilation_cache()))
import jax, jax.numpy as jnp
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.block_until_ready(jax.jit(lambda x: jnp.sin(x) * 2)(jnp.ones(3)))
"""


def child(tmp_path, **env):
    environ = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    environ |= {"JAX_PLATFORMS": "cpu", "XDG_CACHE_HOME": str(tmp_path / "xdg"), **env}
    out = subprocess.run([sys.executable, "-c", CHILD], env=environ, capture_output=True, text=True, check=True)
    return next(line[4:] for line in out.stdout.splitlines() if line.startswith("DIR="))


def entries(path):
    return [p for p in path.rglob("*") if p.is_file()] if path.exists() else []


def test_default_directory_under_xdg_cache_home_fills(tmp_path):
    used = child(tmp_path)
    assert used == str(tmp_path / "xdg" / "mjx-debris" / "jax")
    assert entries(tmp_path / "xdg" / "mjx-debris" / "jax")


def test_jax_compilation_cache_dir_wins(tmp_path):
    used = child(tmp_path, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "mine"))
    assert used == str(tmp_path / "mine") and entries(tmp_path / "mine")
    assert not entries(tmp_path / "xdg")


def test_turned_off(tmp_path):
    assert child(tmp_path, JAX_ENABLE_COMPILATION_CACHE="false") == "None"
    assert not entries(tmp_path / "xdg")
