"""Newton solver caps (iterations / line-search iterations): speed and accuracy while joint limits are active.

Usage: python -m benchmarks.solver_iterations --batch 64 [--steps 100] [--caps 100,50 4,8 2,4]
Every arm joint starts 1% inside one of its limits and is driven into it at 1 rad/s with 20 Nm, so the limit
constraints (the only constraints of the model: contacts are off) are active for the whole rollout. For each
cap pair, in one run: steps/s of `mjx.step` in a jitted, vmapped `lax.scan` (best of 3 after compiling), and the
largest joint-angle difference after `--steps` steps from float64 C MuJoCo with its defaults (100 / 50).
Prints a table and, last, one JSON line.
"""

import argparse
import copy
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from benchmarks.common import compile_all, device_name, device_turn, time_compiled
from mjx_debris import model


def limit_pushing_start(robot, batch):
    """(qpos, qvel, ctrl) of `batch` instances with every arm joint pushed into a random one of its limits."""
    lo, hi = np.asarray(robot.joint_lower), np.asarray(robot.joint_upper)
    upper = np.random.default_rng(0).integers(0, 2, (batch, robot.n_arm)).astype(bool)
    qpos = np.tile(robot.mj.qpos0, (batch, 1))
    qpos[:, robot.idx.arm_qpos] = np.where(upper, 0.99 * hi, 0.99 * lo)
    qvel = np.zeros((batch, robot.mj.nv))
    qvel[:, robot.idx.arm_qvel] = np.where(upper, 1.0, -1.0)
    return qpos, qvel, np.where(upper, 20.0, -20.0)


def c_reference(robot, start, steps):
    """Arm joint angles after `steps` steps of float64 C MuJoCo with its default solver caps."""
    ref = copy.copy(robot.mj)
    ref.opt.iterations, ref.opt.ls_iterations = 100, 50
    out = []
    for qpos, qvel, ctrl in zip(*start):
        d = mujoco.MjData(ref)
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
        for _ in range(steps):
            mujoco.mj_step(ref, d)
        out.append(d.qpos[robot.idx.arm_qpos].copy())
    return np.array(out)


def mjx_rollout(robot, steps):
    def run(qpos, qvel, ctrl):
        d = mjx.make_data(robot.mjx).replace(qpos=qpos, qvel=qvel, ctrl=ctrl)
        return jax.lax.scan(lambda d, _: (mjx.step(robot.mjx, d), None), d, None, length=steps)[0].qpos

    return jax.jit(jax.vmap(run))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--caps", nargs="+", default=["100,50", "4,8", "2,4"], help="iterations,ls_iterations pairs")
    a = p.parse_args()
    caps = [tuple(int(x) for x in c.split(",")) for c in a.caps]
    robots = {c: model.load(model.ModelConfig(solver_iterations=c[0], solver_ls_iterations=c[1])) for c in caps}
    start = limit_pushing_start(robots[caps[0]], a.batch)
    args = tuple(jnp.asarray(x, jnp.float32) for x in start)
    compiled = compile_all({c: (mjx_rollout(r, a.steps), args) for c, r in robots.items()})
    reference = c_reference(robots[caps[0]], start, a.steps)
    arm = robots[caps[0]].idx.arm_qpos
    rows = []
    with device_turn():
        for c in caps:
            rate = a.batch * a.steps / time_compiled(compiled[c], *args)
            error = float(np.max(np.abs(np.asarray(compiled[c](*args))[:, arm] - reference)))
            rows.append({"iterations": c[0], "ls_iterations": c[1], "steps_per_s": rate, "max_error_rad": error})
    print(f"{device_name()}, batch {a.batch}, {a.steps} steps, integrator {model.ModelConfig.integrator}")
    print(f"{'iterations':>10} {'ls_iter':>8} {'steps/s':>12} {'max |q - C| (rad)':>18}")
    for r in rows:
        print(f"{r['iterations']:>10} {r['ls_iterations']:>8} {r['steps_per_s']:>12,.0f} {r['max_error_rad']:>18.2e}")
    print(json.dumps({"device": device_name(), "batch": a.batch, "steps": a.steps, "results": rows}))


if __name__ == "__main__":
    main()
