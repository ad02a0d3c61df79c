"""Raw physics ceiling: mjx.step + mjx.jac of the ee site of our model in a lax.scan, per batch size.

Usage: python benchmarks/mjx_ceiling.py --batch 64 256 [--steps 100] [--integrator rk4|euler]
Prints a table and, last, one JSON line with the numbers.
"""

import argparse
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
from mujoco import mjx

from benchmarks.common import device_name, time_compiled
from mjx_debris import model


def raw_rollout(robot, steps):
    """`steps` physics steps of a batch, each followed by the ee Jacobian (what a controller needs)."""

    def one(d, _):
        d = mjx.step(robot.mjx, d)
        jacp, _ = mjx.jac(robot.mjx, d, d.site_xpos[robot.idx.ee_site], robot.idx.ee_body)
        return d.replace(ctrl=d.ctrl + 1e-3 * jacp[robot.idx.arm_qvel, 0]), None

    return jax.jit(jax.vmap(lambda d: jax.lax.scan(one, d, None, length=steps)[0]))


def batch_data(robot, batch):
    d = model.make_data(robot)
    d = mjx.forward(robot.mjx, d)
    phi = jax.random.uniform(jax.random.PRNGKey(0), (batch, robot.n_arm), minval=-0.5, maxval=0.5)
    return jax.vmap(lambda p: d.replace(qpos=d.qpos.at[robot.idx.arm_qpos].set(p)))(phi)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[64, 256])
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--integrator", default=model.ModelConfig.integrator, choices=sorted(model.INTEGRATORS))
    a = p.parse_args()
    robot = model.load(model.ModelConfig(integrator=a.integrator))
    rollout = raw_rollout(robot, a.steps)
    rows = []
    for b in a.batch:
        t = time_compiled(rollout, batch_data(robot, b))
        rows.append({"batch": b, "steps_per_s": b * a.steps / t})
    print(f"{'batch':>8} {'mjx.step+jac steps/s':>22}   ({device_name()}, {a.integrator}, scan {a.steps})")
    for r in rows:
        print(f"{r['batch']:>8} {r['steps_per_s']:>22,.0f}")
    print(json.dumps({"device": device_name(), "integrator": a.integrator, "steps": a.steps, "results": rows}))


if __name__ == "__main__":
    main()
