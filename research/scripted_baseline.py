"""Scripted baselines: steer the ee straight at the capture point, or round the debris box, one episode per env.

Usage: python -m research.scripted_baseline --task 2 [--policy straight|detour] [--envs 64] [--gain 2.0]
       [--margin 0.12] [--link-push 2.0] [--turn 1.0] [--barrier 2.0] [--safe 0.1] [--spin-weight 0.1] [--momentum M]
       [--shield] [--reach-spin R] [--preset paper]
       [--face-angle LOW HIGH] [--clearance M] [--capture-distance LOW HIGH] [--reach-radius M] [--box-beside-line]
       [--box-beyond-ee] [--workspace-radius M] [--obstacle-gain K] [--obstacle-influence M]
       [--episode-steps N] [--by-reach]
The policies are `mjx_debris.planner`'s (its docstring says how each steers):
- straight: in task 1 it shows that the env and controller let a point be tracked, in task 2 how often the box
  blocks the straight path.
- detour (task 2): it steers the ee only and the controller places the links, so its success rate is a lower
  bound on what the task geometry allows, not an upper one.
With --shield (task 2) either policy's actions pass `planner.shield` first, the safety filter of `env.shield`: the
straight line through it measures the filter under a policy that ignores the box. --reach-spin R adds the
manipulability spin (`planner.manipulability_spin`, R rad/s) to the straight line.
Prints the first episode of each env: success and collision rates, episode lengths, the closest approach to the
capture point (with --by-reach, task 2: also the outcomes in quarters of the scenes by the capture point's distance
from the shoulder, the centre of the reach ball); last, one JSON line.
"""

import argparse
import dataclasses
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import device_name
from mjx_debris import config as config_lib
from mjx_debris import compose
from mjx_debris import env as E
from mjx_debris import model
from mjx_debris import planner


# the env.task fields the flags of the same names replace (--box-beside-line turns off line_blocked)
GEOMETRY_FLAGS = ("face_angle", "clearance", "capture_distance", "reach_radius", "workspace_radius")
# planner.detour's arguments after the gain, from the flags of the same names
DETOUR_FLAGS = ("margin", "link_push", "turn", "barrier", "safe", "spin_weight")


def touching_link(env: E.Env, obs_o: jnp.ndarray) -> jnp.ndarray:
    """Index i (0-based) of the link P_i -> P_i+1 of eq. (33) whose point is nearest a surface point T_k of eq. (32),
    from s_o of eq. (31)."""
    n = E.N_LINKS * env.cfg.n_l
    link_pts, surf_pts = obs_o[3:3 + 3 * n].reshape(n, 3), obs_o[3 + 3 * n:].reshape(-1, 3)
    return jnp.argmin(E.pairwise_distances(link_pts, surf_pts).min(axis=1)) // env.cfg.n_l


def episode_start(env: E.Env, key: jnp.ndarray):
    """The carry of `first_episode_steps` at one env's reset: state, first episode ended, its closest distance, its
    discounted returns, gamma^t."""
    return env.reset(key), jnp.array(False), jnp.array(jnp.inf), jnp.zeros(2), jnp.array(1.0)


def first_episode_steps(env: E.Env, policy, carry, steps: int, gamma: float):
    """`steps` agent steps of one env under policy(state) from `carry` (`episode_start`'s): the carry after them,
    and, where the first episode ended among them, its success, collided, length and the link nearest the box at
    its last step (zeros where it did not)."""

    def step(carry, _):
        state, ended, closest, returns, weight = carry
        state = env.step(state, policy(state))
        done = state.terminated | state.truncated
        closest = jnp.where(ended, closest, jnp.minimum(closest, state.metrics["distance"]))
        returns = jnp.where(ended, returns, returns + weight * jnp.stack([state.reward_c, state.reward_o]))
        record = (~ended & done, state.final["success"], state.terminated & ~state.final["success"],
                  state.final["length"], touching_link(env, state.final_obs_o))
        return (state, ended | done, closest, returns, weight * gamma), record

    carry, (first, *record) = jax.lax.scan(step, carry, None, length=steps)
    return carry, tuple(jnp.sum(jnp.where(first, x, 0)) for x in record)


def first_episodes(env: E.Env, act, keys, gamma: float, plans=None):
    """Per env, of its first episode: success, collided, length, closest distance, the discounted returns
    sum_t gamma^t r_c(t), sum_t gamma^t r_o(t) (what Q_c and Q_o of eqs. (24), (40) estimate at the start), and
    the link nearest the box at its last step. With `plans` (arrays with one row per env), the policy is
    act(state, that env's row)."""

    def one(key, planned):
        policy = act if plans is None else lambda s: act(s, planned)  # noqa: E731
        (_, _, closest, returns, _), (success, collided, length, link) = first_episode_steps(
            env, policy, episode_start(env, key), env.cfg.episode_steps, gamma)
        return success, collided, length, closest, returns[0], returns[1], link

    return jax.jit(jax.vmap(one))(keys, plans)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", type=int, default=2, choices=(1, 2))
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--policy", default="straight", choices=("straight", "detour"))
    p.add_argument("--gain", type=float, help="1/s (default: planner.GAIN for the straight line, the detour's own)")
    p.add_argument("--margin", type=float, default=planner.DETOUR["margin"],
                   help="detour: waypoint standoff and box clearance (m)")
    p.add_argument("--link-push", type=float, default=planner.DETOUR["link_push"],
                   help="detour: push of the arm point nearest the box out of it, in units of the ee speed")
    p.add_argument("--turn", type=float, default=planner.DETOUR["turn"],
                   help="detour: gain (1/s) turning the tool axis toward the box's nearest point (0: no rotation)")
    p.add_argument("--barrier", type=float, default=planner.DETOUR["barrier"],
                   help="detour: rate (1/s) of the arm's barrier on the box (0: off)")
    p.add_argument("--safe", type=float, default=planner.DETOUR["safe"], help="detour: the barrier's clearance (m)")
    p.add_argument("--spin-weight", type=float, default=planner.DETOUR["spin_weight"],
                   help="detour: weight of the spin's change against the velocity's in the barrier's least squares")
    p.add_argument("--momentum", type=float,
                   help="the barrier's bound (the detour's, default 0, and the shield's, default planner.MOMENTUM) "
                        "rises by this times the rate at which a point nears the box now")
    p.add_argument("--shield", action="store_true",
                   help="task 2: the policy's actions through planner.shield (with --momentum)")
    p.add_argument("--reach-spin", type=float, default=0.0,
                   help="straight: the manipulability spin at its full ramp (rad/s; planner.REACH_SPIN for "
                        "the shielded_reach teacher)")
    p.add_argument("--preset", default="paper", choices=sorted(config_lib.PRESETS))
    p.add_argument("--face-angle", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   help="task 2: replaces env.task.face_angle (rad)")
    p.add_argument("--clearance", type=float, help="task 2: replaces env.task.clearance (m)")
    p.add_argument("--capture-distance", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   help="task 2: replaces env.task.capture_distance (m)")
    p.add_argument("--reach-radius", type=float, help="replaces env.task.reach_radius (m)")
    p.add_argument("--box-beside-line", action="store_true",
                   help="task 2: env.task.line_blocked off (the box need not cross the straight line)")
    p.add_argument("--box-beyond-ee", action="store_true",
                   help="task 2: turns on env.task.box_beyond_ee (the box centre farther from the shoulder than the ee)")
    p.add_argument("--workspace-radius", type=float, help="task 1: replaces env.task.workspace_radius (m)")
    p.add_argument("--lambda-lim", type=float, help="replaces controller.lambda_lim (the singularity field's onset)")
    p.add_argument("--episode-steps", type=int, help="replaces env.episode_steps (agent steps per episode)")
    p.add_argument("--by-reach", action="store_true",
                   help="task 2: the outcomes by quarters of the capture point's distance from the shoulder")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    cfg = config_lib.PRESETS[a.preset]
    if a.episode_steps is not None:
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, episode_steps=a.episode_steps))
    geometry = {"line_blocked": False} if a.box_beside_line else {}
    geometry |= {"box_beyond_ee": True} if a.box_beyond_ee else {}
    for name in GEOMETRY_FLAGS:
        if (value := getattr(a, name)) is not None:
            geometry[name] = tuple(value) if isinstance(value, list) else value
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, task=dataclasses.replace(cfg.env.task, **geometry)))
    controller = {"lambda_lim": a.lambda_lim} if a.lambda_lim is not None else {}
    cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, **controller))
    if problems := cfg.problems():
        p.error("; ".join(problems))
    env = compose.make_env(model.load(cfg.model), cfg, a.task)
    if a.policy == "detour" and a.task != 2:
        p.error("--policy detour needs --task 2 (task 1 has no box)")
    if a.policy == "detour" and a.reach_spin:
        p.error("--reach-spin is the straight line's (the detour turns its tool with --turn)")
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.envs)
    if a.gain is None:
        a.gain = planner.GAIN if a.policy == "straight" else planner.DETOUR["gain"]
    if a.policy == "straight":
        policy = planner.straight_line(env, a.gain, a.reach_spin)
    else:
        policy = planner.detour(env, a.gain, **{name: getattr(a, name) for name in DETOUR_FLAGS},
                                momentum=a.momentum or 0.0)
    if a.shield:
        if a.task != 2:
            p.error("--shield needs --task 2 (task 1 has no box)")
        policy = planner.shielded(env, policy, planner.MOMENTUM if a.momentum is None else a.momentum)
    success, collided, length, closest, return_c, return_o, link = map(
        np.asarray, first_episodes(env, policy, keys, cfg.td3.gamma))
    success, collided = success.astype(bool), collided.astype(bool)
    outcomes = {"success": success, "collision": collided, "timeout": ~success & ~collided}
    result = {"device": device_name(), "task": a.task, "policy": a.policy, "envs": a.envs, "gain": a.gain,
              "episode_steps": cfg.env.episode_steps,
              **{name: getattr(cfg.env.task, name) for name in GEOMETRY_FLAGS + ("line_blocked", "box_beyond_ee")},
              **{name: getattr(a, name) if a.policy == "detour" else None for name in DETOUR_FLAGS},
              "momentum": a.momentum,  # None: the barriers' defaults (0 for the detour, planner.MOMENTUM shielded)
              "shield": a.shield, "reach_spin": a.reach_spin if a.policy == "straight" else None,
              "lambda_lim": cfg.controller.lambda_lim,
              "success_rate": float(success.mean()), "collision_rate": float(collided.mean()),
              "median_length": float(np.median(length)), "median_closest_m": float(np.median(closest)),
              "collisions_by_link": np.bincount(link[collided], minlength=E.N_LINKS).tolist(),
              "discounted_returns": {name: {"episodes": int(m.sum()), "return_c": float(return_c[m].mean()),
                                            "return_o": float(return_o[m].mean())}
                                     for name, m in outcomes.items() if m.any()}}
    print(f"task {a.task}, {a.policy} policy, {a.envs} episodes, gain {a.gain}/s ({result['device']}): "
          f"success {result['success_rate']:.3f}, debris collision {result['collision_rate']:.3f}, "
          f"median length {result['median_length']:.0f} steps, "
          f"median closest approach {result['median_closest_m']:.3f} m")
    if a.task == 2:
        print(f"  collisions by the link nearest the box, P_1 -> P_2 first: {result['collisions_by_link']}")
    if a.by_reach and a.task == 2:
        points = np.asarray(jax.jit(jax.vmap(env.reset))(keys).task.capture_pos)  # the scenes first_episodes ran
        reach = np.linalg.norm(points - np.asarray(env.shoulder), axis=1)
        edges = np.percentile(reach, [0, 25, 50, 75, 100])
        result["by_reach"] = []
        for low, high in zip(edges[:-1], edges[1:]):
            m = (reach >= low) & (reach <= high)
            row = {"low_m": float(low), "high_m": float(high), "episodes": int(m.sum()),
                   **{name: float(o[m].mean()) for name, o in outcomes.items()}}
            result["by_reach"].append(row)
            print(f"  point {low:.3f}-{high:.3f} m from the shoulder ({row['episodes']} episodes): success "
                  f"{row['success']:.2f}, debris collision {row['collision']:.2f}, timeout {row['timeout']:.2f}")
    for name, r in result["discounted_returns"].items():
        print(f"  {name} ({r['episodes']} episodes): mean discounted return r_c {r['return_c']:.1f}, "
              f"r_o {r['return_o']:.2f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
