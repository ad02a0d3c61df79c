"""`pip install .` (not editable): the wheel carries the model as package data, and the installed package loads it
from any working directory, with no source tree on its path; its mjx-debris-train command runs."""

import json
import subprocess
import sys

from conftest import ROOT


def test_the_wheel_installs_and_loads_the_model(tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(wheels), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = wheels.glob("mjx_debris-*.whl")
    venv = tmp_path / "venv"  # the suite's dependencies from the outer environment, the package from the wheel alone
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)], check=True,
                   timeout=120)
    python = venv / "bin" / "python"
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                              "--no-index", str(wheel)], capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stderr[-3000:]
    probe = ("import json, mjx_debris; from mjx_debris import model; robot = model.load(); "
             "print(json.dumps({'package': mjx_debris.__file__, 'mjcf': str(model.DEFAULT_MJCF), 'nv': robot.mj.nv}))")
    r = subprocess.run([str(python), "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env={"PATH": "/usr/bin:/bin", "JAX_PLATFORMS": "cpu"})
    assert r.returncode == 0, r.stderr[-3000:]
    loaded = json.loads(r.stdout.strip().splitlines()[-1])
    assert loaded["package"].startswith(str(venv)) and loaded["mjcf"].startswith(str(venv)), loaded
    assert loaded["nv"] == 13  # the base's free joint and the seven arm joints
    cli = subprocess.run([str(venv / "bin" / "mjx-debris-train"), "--preset", "nonsense"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300, env={"PATH": "/usr/bin:/bin", "JAX_PLATFORMS": "cpu"})
    assert cli.returncode == 2 and cli.stderr.startswith("error: --preset 'nonsense'"), cli.stderr[-2000:]
