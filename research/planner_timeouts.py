"""Where the detour planner's timeouts stand: the first episode of each env traced step by step (task 2, the
paper preset's scenes), the timeouts summarised: distance and its progress, the link point nearest the box, how much
of the action the barrier leaves, manipulability, the capture point's distance from the shoulder.

Usage: python -m research.planner_timeouts [--envs 256] [--seed 0] [--spin-weight 0.1]
"""

import argparse

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import device_name
from mjx_debris import config as config_lib
from mjx_debris import compose
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import model
from mjx_debris import planner
from mjx_debris import tasks


def traces(env: E.Env, act, nominal, keys) -> dict:
    """Per env and step: ee distance, the ee's and the nearest link point's box
    clearances and that point's index, the linear action's norm from `act` and from `nominal` (no barrier),
    manipulability, the end flags, and the capture point's distance from the shoulder."""
    half = env.cfg.task.box_half_size

    def one(key):
        def step(state, _):
            frames = K.forward_kinematics(env.robot, state.data.qpos)
            t, p = state.task, frames[-1, :3, 3]
            clear = planner.link_clearances(env, state, frames)[0]
            action = act(state)
            new = env.step(state, action)
            return new, {"dist": jnp.linalg.norm(p - t.capture_pos),
                         "ee_clear": tasks.box_distance(p, t.debris_pos, t.debris_quat, half),
                         "link_min": clear.min(), "link_arg": jnp.argmin(clear), "a": jnp.linalg.norm(action[:3]),
                         "a0": jnp.linalg.norm(nominal(state)[:3]), "lam": new.metrics["manipulability"],
                         "done": new.terminated | new.truncated, "truncated": new.truncated,
                         "success": new.final["success"], "reach": jnp.linalg.norm(t.capture_pos - env.shoulder)}

        return jax.lax.scan(step, env.reset(key), None, length=env.cfg.episode_steps)[1]

    return {k: np.asarray(v) for k, v in jax.jit(jax.vmap(one))(keys).items()}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--spin-weight", type=float, default=planner.DETOUR["spin_weight"])
    a = p.parse_args()
    cfg = config_lib.PRESETS["paper"]
    env = compose.make_env(model.load(cfg.model), cfg, 2)
    r = traces(env, planner.detour(env, spin_weight=a.spin_weight), planner.detour(env, barrier=0.0),
               jax.random.split(jax.random.PRNGKey(a.seed), a.envs))
    envs = np.arange(a.envs)
    first = np.argmax(r["done"], axis=1)  # the first episode's last step (every episode ends by truncation)
    success = r["success"][envs, first]
    timeout = r["truncated"][envs, first] & ~success
    t = np.flatnonzero(timeout)
    pct = lambda x: np.percentile(x, [10, 50, 90]).round(3).tolist()  # noqa: E731
    print(f"{a.envs} first episodes, spin weight {a.spin_weight} ({device_name()}): success {success.mean():.3f}, "
          f"timeout {timeout.mean():.3f}; {len(t)} timeouts, percentiles 10/50/90:")
    print(f"  final distance {pct(r['dist'][t, -1])} m, its change over the last 30 steps "
          f"{pct(r['dist'][t, -31] - r['dist'][t, -1])} m")
    nearest = np.bincount(r["link_arg"][t, -1], minlength=21).tolist()
    print(f"  nearest link point at the end (eq. (33) order): {nearest}")
    print(f"  the capture point's distance from the shoulder: {pct(r['reach'][t, 0])} m, in the successes "
          f"{pct(r['reach'][envs[success], 0])} m")
    for name, group in (("nearest point the last one", t[r["link_arg"][t, -1] == 20]),
                        ("nearest point another one", t[r["link_arg"][t, -1] != 20])):
        if len(group):
            print(f"  {name} ({len(group)}): its clearance {np.median(r['link_min'][group, -1]):.3f} m, the ee's "
                  f"{np.median(r['ee_clear'][group, -1]):.3f} m, linear action "
                  f"{np.median(r['a'][group, -10:].mean(1)):.2f} (without the barrier "
                  f"{np.median(r['a0'][group, -10:].mean(1)):.2f}), "
                  f"manipulability {np.median(r['lam'][group, -1]):.3f}")
    print(f"  manipulability at capture in the successes: {np.median(r['lam'][envs[success], first[success]]):.3f}")


if __name__ == "__main__":
    main()
