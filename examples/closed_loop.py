"""One closed-loop run of the controller: a step to a reachable pose, then tracking it at 0.02 m/s.

Usage: python examples/closed_loop.py [--out docs/closed_loop.png]
Plots position error, orientation error and manipulability against time.
"""

import argparse
import pathlib

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import jaxlie
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from mjx_debris import controller as C  # noqa: E402
from mjx_debris import kinematics as K  # noqa: E402
from mjx_debris import model  # noqa: E402

HOME = np.array([0.0, 0.7, 0.0, -1.4, 0.0, 0.9, 0.0])
SUBSTEPS, STEP_PERIODS, TRACK_PERIODS = 20, 30, 50


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="docs/closed_loop.png")
    a = p.parse_args()
    robot = model.load()
    cfg = C.ControllerConfig()
    d = mjx.forward(robot.mjx, model.make_data(robot, phi=HOME))
    state = C.init_state(robot, d)
    g0 = C.ee_pose(robot, d)
    qpos_goal = d.qpos.at[robot.idx.arm_qpos].add(jnp.array([0.25, -0.2, 0.2, 0.25, -0.2, 0.2, 0.2]))
    goal = jaxlie.SE3.from_matrix(K.forward_kinematics(robot, qpos_goal)[-1])  # reachable by construction
    dist = float(jnp.linalg.norm(goal.translation() - g0.translation()))
    angle = float(jnp.rad2deg(jnp.linalg.norm((g0.rotation().inverse() @ goal.rotation()).log())))
    vel = jnp.array([0.0, 0.02, 0.0])

    def period(carry, k):
        d, state = carry
        moving = k >= STEP_PERIODS
        t = jnp.maximum(k + 1 - STEP_PERIODS, 0) * SUBSTEPS * robot.mjx.opt.timestep
        g_t = jaxlie.SE3.from_rotation_and_translation(goal.rotation(), goal.translation() + vel * t)
        twist = jnp.where(moving, jnp.concatenate([goal.rotation().inverse() @ vel, jnp.zeros(3)]), 0.0)
        d, state, info = C.control_period(robot, cfg, state, d, g_t, twist, SUBSTEPS)
        return (d, state), (info["position_error"], info["orientation_error"], info["manipulability"])

    run = jax.jit(lambda d, s: jax.lax.scan(period, (d, s), jnp.arange(STEP_PERIODS + TRACK_PERIODS))[1])
    pos, rot, lam = (np.asarray(x).reshape(-1) for x in run(d, state))
    t = np.arange(pos.size) * robot.mjx.opt.timestep
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    ax[0].semilogy(t, pos * 1000)
    ax[0].set_ylabel("position error (mm)")
    ax[1].semilogy(t, np.rad2deg(rot))
    ax[1].set_ylabel("orientation error (deg)")
    ax[2].plot(t, lam)
    ax[2].axhline(cfg.lambda_lim, color="r", ls="--", label="lambda_lim (field on below)")
    ax[2].set_ylabel("manipulability")
    ax[2].legend()
    ax[2].set_xlabel("time (s)")
    for axis in ax:
        axis.axvline(STEP_PERIODS * SUBSTEPS * robot.mjx.opt.timestep, color="k", lw=0.8)
    ax[0].set_title(f"step to a pose {dist:.2f} m / {angle:.0f} deg away, then tracking at 0.02 m/s (after the line)")
    fig.tight_layout()
    out = pathlib.Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}; final position error {pos[-1] * 1000:.2f} mm, min manipulability {lam.min():.4f}")


if __name__ == "__main__":
    main()
