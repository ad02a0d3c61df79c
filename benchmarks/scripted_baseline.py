"""A scripted baseline: steer the ee straight at the capture point (ignoring the debris box), one episode per env.

Usage: python -m benchmarks.scripted_baseline --task 2 [--envs 64] [--gain 2.0] [--preset paper]
The action is the ee body twist that a proportional law asks for: linear part gain * (P_tar - P_ee) in the ee
frame, in units of env.max_linear_twist and clipped to [-1, 1]; angular part zero. What the learned policy must beat:
in task 1 it shows that the env and controller let a point be tracked, in task 2 how often the box blocks the
straight path. Prints the first episode of each env: success and collision rates, episode lengths, the closest
approach to the capture point; last, one JSON line.
"""

import argparse
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import device_name
from mjx_debris import config as config_lib
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import model


def straight_line_policy(env: E.Env, gain: float):
    def act(state: E.State) -> jnp.ndarray:
        ee = K.forward_kinematics(env.robot, state.data.qpos)[-1]
        error_in_ee = ee[:3, :3].T @ (state.task.capture_pos - ee[:3, 3])
        return jnp.concatenate([jnp.clip(gain * error_in_ee / env.cfg.max_linear_twist, -1.0, 1.0), jnp.zeros(3)])

    return act


def first_episodes(env: E.Env, act, keys):
    """Per env: (success, collided, length, closest distance) of its first episode."""

    def one(key):
        def step(carry, _):
            state, ended, closest = carry
            state = env.step(state, act(state))
            done = state.terminated | state.truncated
            closest = jnp.where(ended, closest, jnp.minimum(closest, state.metrics["distance"]))
            record = (~ended & done, state.final["success"], state.terminated & ~state.final["success"],
                      state.final["length"])
            return (state, ended | done, closest), record

        (_, _, closest), (first, success, collided, length) = jax.lax.scan(
            step, (env.reset(key), jnp.array(False), jnp.array(jnp.inf)), None, length=env.cfg.episode_steps)
        pick = lambda x: jnp.sum(jnp.where(first, x, 0))
        return pick(success), pick(collided), pick(length), closest

    return jax.jit(jax.vmap(one))(keys)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", type=int, default=2, choices=(1, 2))
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--gain", type=float, default=2.0, help="1/s")
    p.add_argument("--preset", default="paper", choices=sorted(config_lib.PRESETS))
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    cfg = config_lib.PRESETS[a.preset]
    env = E.make_env(model.load(cfg.model), cfg.env, cfg.controller, a.task)
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.envs)
    success, collided, length, closest = map(np.asarray, first_episodes(env, straight_line_policy(env, a.gain), keys))
    result = {"device": device_name(), "task": a.task, "envs": a.envs, "gain": a.gain,
              "success_rate": float(success.mean()), "collision_rate": float(collided.mean()),
              "median_length": float(np.median(length)), "median_closest_m": float(np.median(closest))}
    print(f"task {a.task}, {a.envs} episodes, gain {a.gain}/s ({result['device']}): success {result['success_rate']:.3f}, "
          f"debris collision {result['collision_rate']:.3f}, median length {result['median_length']:.0f} steps, "
          f"median closest approach {result['median_closest_m']:.3f} m")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
