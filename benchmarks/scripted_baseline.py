"""Scripted baselines: steer the ee straight at the capture point, or round the debris box, one episode per env.

Usage: python -m benchmarks.scripted_baseline --task 2 [--policy straight|detour] [--envs 64] [--gain 2.0]
       [--margin 0.12] [--link-push 2.0] [--preset paper]
The action is the ee body twist that a proportional law asks for: linear part gain * (goal - P_ee) in the ee
frame, in units of env.max_linear_twist and clipped to [-1, 1]; angular part zero.
- straight: goal = P_tar, the box ignored. In task 1 it shows that the env and controller let a point be tracked,
  in task 2 how often the box blocks the straight path.
- detour (task 2): a planner that knows the box. While the ee is behind the plane of the capture face, the goal is
  a waypoint `margin` in front of P_tar along the face normal, and within `margin` of the box the part of the
  velocity that points into the box is replaced by a push out of it, so the ee slides round; once in front of that
  plane it goes straight to P_tar. The arm point of eq. (33) nearest the box, when within `margin` of it, adds a
  push of `link_push` times the ee speed (scaled by how deep it is) along that point's way out of the box to the
  ee velocity. It steers the ee only and the controller places the links, so its success rate is a lower bound
  on what the task geometry allows, not an upper one.
Prints the first episode of each env: success and collision rates, episode lengths, the closest approach to the
capture point; last, one JSON line.
"""

import argparse
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import jaxlie
import numpy as np

from benchmarks.common import device_name
from mjx_debris import config as config_lib
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import model
from mjx_debris import tasks


def straight_line_policy(env: E.Env, gain: float):
    def act(state: E.State) -> jnp.ndarray:
        ee = K.forward_kinematics(env.robot, state.data.qpos)[-1]
        error_in_ee = ee[:3, :3].T @ (state.task.capture_pos - ee[:3, 3])
        return jnp.concatenate([jnp.clip(gain * error_in_ee / env.cfg.max_linear_twist, -1.0, 1.0), jnp.zeros(3)])

    return act


def detour_policy(env: E.Env, gain: float, margin: float, link_push: float):
    """The task-2 planner of the module docstring: a world-frame ee velocity, sent as the ee body twist action."""
    half = env.cfg.task.box_half_size
    front = half[0] + env.cfg.task.capture_standoff  # capture point's height over the box centre along the normal

    def act(state: E.State) -> jnp.ndarray:
        frames = K.forward_kinematics(env.robot, state.data.qpos)
        ee, t = frames[-1], state.task
        p = ee[:3, 3]
        normal = jaxlie.SO3(t.debris_quat).as_matrix()[:, 0]
        in_front = (p - t.debris_pos) @ normal >= front
        goal = jnp.where(in_front, t.capture_pos, t.capture_pos + margin * normal)
        velocity = gain * (goal - p)
        clearance, outward = jax.value_and_grad(tasks.box_distance)(p, t.debris_pos, t.debris_quat, half)
        outward = outward / jnp.maximum(jnp.linalg.norm(outward), 1e-9)
        speed = jnp.linalg.norm(velocity)
        slide = velocity - jnp.minimum(velocity @ outward, 0.0) * outward
        slide = slide + speed * jnp.clip((margin - clearance) / margin, 0.0, 1.0) * outward
        velocity = jnp.where(in_front | (clearance > margin), velocity, slide)
        pts = E.link_points(frames[:, :3, 3], env.cfg.n_l)
        link_clear, link_out = jax.vmap(jax.value_and_grad(tasks.box_distance), (0, None, None, None))(
            pts, t.debris_pos, t.debris_quat, half)
        i = jnp.argmin(link_clear)
        push = link_push * speed * jnp.clip((margin - link_clear[i]) / margin, 0.0, 1.0)
        velocity = velocity + push * link_out[i] / jnp.maximum(jnp.linalg.norm(link_out[i]), 1e-9)
        return jnp.concatenate([jnp.clip(ee[:3, :3].T @ velocity / env.cfg.max_linear_twist, -1.0, 1.0), jnp.zeros(3)])

    return act


def first_episodes(env: E.Env, act, keys, gamma: float):
    """Per env, of its first episode: success, collided, length, closest distance, and the discounted returns
    sum_t gamma^t r_c(t), sum_t gamma^t r_o(t) (what Q_c and Q_o of eqs. (24), (40) estimate at the start)."""

    def one(key):
        def step(carry, _):
            state, ended, closest, returns, weight = carry
            state = env.step(state, act(state))
            done = state.terminated | state.truncated
            closest = jnp.where(ended, closest, jnp.minimum(closest, state.metrics["distance"]))
            returns = jnp.where(ended, returns, returns + weight * jnp.stack([state.reward_c, state.reward_o]))
            record = (~ended & done, state.final["success"], state.terminated & ~state.final["success"],
                      state.final["length"])
            return (state, ended | done, closest, returns, weight * gamma), record

        start = (env.reset(key), jnp.array(False), jnp.array(jnp.inf), jnp.zeros(2), jnp.array(1.0))
        (_, _, closest, returns, _), (first, success, collided, length) = jax.lax.scan(
            step, start, None, length=env.cfg.episode_steps)
        pick = lambda x: jnp.sum(jnp.where(first, x, 0))
        return pick(success), pick(collided), pick(length), closest, returns[0], returns[1]

    return jax.jit(jax.vmap(one))(keys)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", type=int, default=2, choices=(1, 2))
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--policy", default="straight", choices=("straight", "detour"))
    p.add_argument("--gain", type=float, default=2.0, help="1/s")
    p.add_argument("--margin", type=float, default=0.12, help="detour: waypoint standoff and box clearance (m)")
    p.add_argument("--link-push", type=float, default=2.0,
                   help="detour: push of the arm point nearest the box out of it, in units of the ee speed")
    p.add_argument("--preset", default="paper", choices=sorted(config_lib.PRESETS))
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    cfg = config_lib.PRESETS[a.preset]
    env = E.make_env(model.load(cfg.model), cfg.env, cfg.controller, a.task)
    if a.policy == "detour" and a.task != 2:
        p.error("--policy detour needs --task 2 (task 1 has no box)")
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.envs)
    if a.policy == "straight":
        policy = straight_line_policy(env, a.gain)
    else:
        policy = detour_policy(env, a.gain, a.margin, a.link_push)
    success, collided, length, closest, return_c, return_o = map(
        np.asarray, first_episodes(env, policy, keys, cfg.td3.gamma))
    success, collided = success.astype(bool), collided.astype(bool)
    outcomes = {"success": success, "collision": collided, "timeout": ~success & ~collided}
    result = {"device": device_name(), "task": a.task, "policy": a.policy, "envs": a.envs, "gain": a.gain,
              "margin": a.margin if a.policy == "detour" else None,
              "link_push": a.link_push if a.policy == "detour" else None,
              "success_rate": float(success.mean()), "collision_rate": float(collided.mean()),
              "median_length": float(np.median(length)), "median_closest_m": float(np.median(closest)),
              "discounted_returns": {name: {"episodes": int(m.sum()), "return_c": float(return_c[m].mean()),
                                            "return_o": float(return_o[m].mean())}
                                     for name, m in outcomes.items() if m.any()}}
    print(f"task {a.task}, {a.policy} policy, {a.envs} episodes, gain {a.gain}/s ({result['device']}): "
          f"success {result['success_rate']:.3f}, debris collision {result['collision_rate']:.3f}, "
          f"median length {result['median_length']:.0f} steps, "
          f"median closest approach {result['median_closest_m']:.3f} m")
    for name, r in result["discounted_returns"].items():
        print(f"  {name} ({r['episodes']} episodes): mean discounted return r_c {r['return_c']:.1f}, "
              f"r_o {r['return_o']:.2f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
