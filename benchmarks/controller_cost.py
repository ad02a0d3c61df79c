"""Controller cost and tracking quality: manipulability gradient once per control period vs every substep.

Usage: python -m benchmarks.controller_cost --batch 32 [--periods 20] [--precision highest default]
In one run on one device: raw mjx.step + jac (the ceiling), then the controlled step in both modes, each
with the worst position error while tracking a target moving at 0.02 m/s (after 1 s of settling), under each
matmul precision given (jax.default_matmul_precision around physics and controller, as `env.step` applies
EnvConfig.physics_precision; "default" is TF32 on recent NVIDIA GPUs, no change on a CPU).
Prints a table and, last, one JSON line.
"""

import argparse
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
from mujoco import mjx

from benchmarks.common import compile_all, device_name, device_turn, time_compiled
from benchmarks.mjx_ceiling import batch_data, raw_rollout
from mjx_debris import controller as C
from mjx_debris import model

HOME = np.array([0.0, 0.7, 0.0, -1.4, 0.0, 0.9, 0.0])
SUBSTEPS = 20


def tracking_rollout(robot, cfg, periods):
    def run(phi, vel):
        d = mjx.forward(robot.mjx, model.make_data(robot, phi=phi))
        state = C.init_state(robot, d)
        g0 = C.ee_pose(robot, d)
        twist = jnp.concatenate([g0.rotation().inverse() @ vel, jnp.zeros(3)])

        def period(carry, k):
            d, state = carry
            t = (k + 1) * SUBSTEPS * robot.mjx.opt.timestep
            g_t = jaxlie.SE3.from_rotation_and_translation(g0.rotation(), g0.translation() + vel * t)
            d, state, info = C.control_period(robot, cfg, state, d, g_t, twist, SUBSTEPS)
            return (d, state), info["position_error"]

        return jax.lax.scan(period, (d, state), jnp.arange(periods))[1].reshape(-1)

    return jax.jit(jax.vmap(run))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--periods", type=int, default=20)
    p.add_argument("--precision", nargs="+", default=["highest"], choices=("highest", "high", "default"))
    a = p.parse_args()
    robot = model.load()
    steps = a.periods * SUBSTEPS
    rng = np.random.default_rng(0)
    phi = jnp.asarray(HOME + rng.uniform(-0.3, 0.3, (a.batch, 7)), jnp.float32)
    vel = rng.normal(size=(a.batch, 3))
    vel = jnp.asarray(0.02 * vel / np.linalg.norm(vel, axis=1, keepdims=True), jnp.float32)
    modes = [(precision, every) for precision in a.precision for every in (False, True)]
    fns = {}
    for precision, every in modes:
        with jax.default_matmul_precision(precision):
            fns[precision, every] = tracking_rollout(robot, C.ControllerConfig(gradient_every_substep=every), a.periods)
    jobs = {mode: (fn, (phi, vel)) for mode, fn in fns.items()}
    with jax.default_matmul_precision(a.precision[0]):  # the precision is read when tracing (in compile_all)
        compiled = compile_all({**{m: j for m, j in jobs.items() if m[0] == a.precision[0]},
                                "raw": (raw_rollout(robot, steps), (batch_data(robot, a.batch),))})
    for precision in a.precision[1:]:
        with jax.default_matmul_precision(precision):
            compiled |= compile_all({m: j for m, j in jobs.items() if m[0] == precision})
    rows = []
    with device_turn():
        raw = a.batch * steps / time_compiled(compiled["raw"], batch_data(robot, a.batch))
        for precision, every in modes:
            f = compiled[precision, every]
            rate = a.batch * steps / time_compiled(f, phi, vel)
            err = float(jnp.max(f(phi, vel)[:, 10 * SUBSTEPS:]))
            rows.append({"precision": precision, "gradient": "every substep" if every else "once per period",
                         "steps_per_s": rate, "ratio_to_raw": rate / raw, "max_position_error_m": err})
    print(f"{device_name()}, batch {a.batch}, {steps} physics steps; raw mjx.step+jac: {raw:,.0f} steps/s")
    print(f"{'precision':>9} {'gradient':>16} {'steps/s':>12} {'ratio':>7} {'max pos err (m)':>16}")
    for r in rows:
        print(f"{r['precision']:>9} {r['gradient']:>16} {r['steps_per_s']:>12,.0f} {r['ratio_to_raw']:>7.2f} "
              f"{r['max_position_error_m']:>16.2e}")
    print(json.dumps({"device": device_name(), "batch": a.batch, "raw_steps_per_s": raw, "results": rows}))


if __name__ == "__main__":
    main()
