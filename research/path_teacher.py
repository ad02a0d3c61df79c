"""A teacher that plans the path, then steers the ee along it. For the first task-2 scene of each env (the paper
preset's scenes, the same keys as research/scripted_baseline.py), gradient descent (Adam) on a path of
`waypoints` arm configurations from the start angles, from `starts` initial guesses (the start itself, then straight
lines to random angles within the joint limits), minimizing a penalty: path length, the link points of eq. (33)
(at the waypoints and the segments' midpoints) nearer the box than `safe` (`tasks.box_distance`), the ee's distance
from the capture point at the end, and the joint limits; the base moves with the arm as the first-order zero-momentum
coupling of eqs. (4)-(5) from the start (`kinematics.coupled_qpos`). A path counts as found when it ends within
`tolerance` of the capture point and every link point along it (8 per segment) stays more than k_o5 from the
surface points of eq. (32) (the collision test of eq. (38)); the shortest such path of the starts is kept.
Then the env runs the first episode under the ee twist that tracks the path in time: the reference angles move
one waypoint per `segment_steps` agent steps, the twist is J (gain (reference - phi) + the reference's rate), J the
coupled ee Jacobian of `planner.arm_jacobians`, through the detour's barrier on the link points (`planner.
barrier_action`, rate `barrier` > 0). The twist carries 6 of the 7 joint rates: the controller
resolves it by its J^+ and nullspace term, so the plan's self-motion is not followed unless `--internal-rate`
commands it too (the env action's 7th entry). With `--handover`, the detour planner (`planner.detour`) steers the
ee from where it is once the path's time is up, and from the start where no path was found; with `--replan-at`, a
second path is planned from the state reached at that step and tracked before the handover; with `--replan-every`,
a path is planned again every so many steps, warm-started from the current one (a receding horizon).

Prints how many paths were found and the episodes' outcomes split by that (with `--trace`, the joint error to the
path and its part along the self-motion); last, one JSON line.
Usage: python -m research.path_teacher [--envs 256] [--seed 0] [--waypoints 8] [--iters 200] [--starts 4]
       [--safe 0.08] [--segment-steps 8] [--gain 2.0] [--barrier 2.0] [--k-lambda K] [--internal-rate]
       [--trace] [--handover] [--replan-at STEP | --replan-every STEPS] [--replan-waypoints 4]
       [--replan-iters N] [--replan-starts N] [--barrier-safe M] [--save FILE]
"""

import argparse
import dataclasses
import json
import time

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np
import optax

from research.capture_feasibility import arm_geometry, scene_of
from benchmarks.common import device_name
from research.scripted_baseline import episode_start, first_episode_steps, first_episodes
from mjx_debris import config as config_lib
from mjx_debris import controller as C
from mjx_debris import compose
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import model
from mjx_debris import planner
from mjx_debris import tasks

PENALTY = {"length": 0.05, "clearance": 1000.0, "goal": 1000.0, "limits": 100.0}  # weights of the path's cost
LEARNING_RATE = 0.02  # Adam, rad per step


def path_planner(env: E.Env, waypoints: int, iters: int, starts: int, safe: float, tolerance: float):
    """plan(start state, key) -> (found, the path (waypoints + 1, 7) from the start angles, its end's distance from
    the capture point) for one env."""
    robot, half = env.robot, env.cfg.task.box_half_size
    lower, upper = robot.joint_lower, robot.joint_upper
    optimizer = optax.adam(LEARNING_RATE)

    def cost(free, scene, task):
        path = jnp.concatenate([scene["qpos"][robot.idx.arm_qpos][None], free])
        checked = jnp.concatenate([path[1:], 0.5 * (path[1:] + path[:-1])])
        links = jax.vmap(lambda phi: arm_geometry(env, scene, phi)[1])(checked)
        clearance = tasks.box_distance(links, task.debris_pos, task.debris_quat, half)
        return (PENALTY["length"] * waypoints * jnp.sum((path[1:] - path[:-1]) ** 2)
                + PENALTY["clearance"] * jnp.sum(jnp.maximum(safe - clearance, 0.0) ** 2)
                + PENALTY["goal"] * jnp.sum((arm_geometry(env, scene, path[-1])[0] - scene["capture"]) ** 2)
                + PENALTY["limits"] * jnp.sum(jnp.maximum(free - upper, 0.0) ** 2
                                              + jnp.maximum(lower - free, 0.0) ** 2))

    def descend(scene, task, free):
        def step(carry, _):
            free, opt_state = carry
            update, opt_state = optimizer.update(jax.grad(cost)(free, scene, task), opt_state)
            return (free + update, opt_state), None

        return jax.lax.scan(step, (free, optimizer.init(free)), None, iters)[0][0]

    def verdict(scene, path):
        along = jnp.linspace(0.0, 1.0, 8, endpoint=False)
        dense = (path[:-1, None] + along[None, :, None] * (path[1:] - path[:-1])[:, None]).reshape(-1, path.shape[1])
        gap = jax.vmap(lambda phi: jnp.min(E.pairwise_distances(arm_geometry(env, scene, phi)[1], scene["surface"])))(
            jnp.concatenate([dense, path[-1:]]))
        miss = jnp.linalg.norm(arm_geometry(env, scene, path[-1])[0] - scene["capture"])
        return (miss <= tolerance) & (jnp.min(gap) > env.cfg.k_o5), miss

    def plan(state, key, guess=None):
        scene, phi0 = scene_of(env, state), state.data.qpos[robot.idx.arm_qpos]
        ends = jnp.concatenate([phi0[None], jax.random.uniform(key, (starts - 1, phi0.size), minval=lower,
                                                                maxval=upper)])
        fraction = (jnp.arange(1, waypoints + 1) / waypoints)[:, None]
        guesses = jax.vmap(lambda end: phi0 + fraction * (end - phi0))(ends)
        if guess is not None:  # the warm start replaces the first guess (staying at the start), and wins when found
            guesses = guesses.at[0].set(guess)
        frees = jax.vmap(lambda free: descend(scene, state.task, free))(guesses)
        paths = jax.vmap(lambda free: jnp.concatenate([phi0[None], free]))(frees)
        found, miss = jax.vmap(lambda path: verdict(scene, path))(paths)
        length = jnp.where(found, jnp.sum(jnp.diff(paths, axis=1) ** 2, axis=(1, 2)), jnp.inf)
        best = jnp.where(found.any(), jnp.argmin(length), jnp.argmin(miss))
        if guess is not None:
            best = jnp.where(found[0], 0, best)
        return found[best], paths[best], miss[best]

    return plan


def path_at(path: jnp.ndarray, u, period: float) -> tuple[jnp.ndarray, jnp.ndarray]:
    """The path's angles at u segments from its start (clipped to its ends), and their rate at `period` s a segment."""
    u = jnp.clip(u, 0.0, path.shape[0] - 1.0)
    i = jnp.floor(u).astype(jnp.int32)
    j = jnp.minimum(i + 1, path.shape[0] - 1)
    rate = jnp.where(u < path.shape[0] - 1, (path[j] - path[i]) / period, 0.0)
    return path[i] + (u - i) * (path[j] - path[i]), rate


def path_reference(env: E.Env, segment_steps: int):
    """reference(state, path, start) -> the path's angles and their rate at the state's next agent step, one
    waypoint per `segment_steps` agent steps from agent step `start` of the episode on."""
    period = segment_steps * env.cfg.control_period

    def reference(state: E.State, path: jnp.ndarray, start) -> tuple[jnp.ndarray, jnp.ndarray]:
        return path_at(path, (state.episode_length + 1 - start) / segment_steps, period)

    return reference


def path_tracker(env: E.Env, segment_steps: int, gain: float, barrier: float, internal: bool = False,
                 handover: bool = False, safe: float = planner.SAFE):
    """act(state, (path, found, start)) -> action for one env: the twist that tracks the path in time from agent step
    `start` on (module docstring); with `internal`, a 7th entry: the joint rate's part along the null vector Z
    (eq. 15) as the internal motion rate; with `handover`, the detour planner's action (`planner.detour`, internal
    rate 0) once the path's time is up, and from the start where no path was found."""
    robot, reference_of = env.robot, path_reference(env, segment_steps)
    detour = planner.detour(env)

    def act(state: E.State, plan: tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]) -> jnp.ndarray:
        path, found, start = plan
        reference, rate = reference_of(state, path, start)
        phi = state.data.qpos[robot.idx.arm_qpos]
        jac = planner.arm_jacobians(env, state.data)[0]
        joint_rate = gain * (reference - phi) + rate
        twist = jac @ joint_rate
        frames = K.forward_kinematics(robot, state.data.qpos)
        clear, out = planner.link_clearances(env, state, frames)
        action = planner.barrier_action(env, state, frames, clear, out, twist[:3], twist[3:], barrier, safe,
                                        planner.SPIN_WEIGHT)
        internal_rate = C.null_vector(jac) @ joint_rate
        if handover:
            path_done = ~found | (state.episode_length + 1 - start >= (path.shape[0] - 1) * segment_steps)
            action = jnp.where(path_done, detour(state), action)
            internal_rate = jnp.where(path_done, 0.0, internal_rate)
        return jnp.append(action, internal_rate) if internal else action

    return act


def replanned_episodes(env: E.Env, act, replan, replan_at: int, gamma: float, keys, plans, plan_keys):
    """scripted_baseline.first_episodes' success, collided and closest distance with the policy act(state, plan),
    where each env's plan is its row of `plans` until agent step `replan_at`, then replan(state, key)'s path from the
    state reached then, tracked from that step on; also whether the first episode was still on at that step and
    whether the second plan found a path."""

    def one(key, plan, plan_key):
        carry, head = first_episode_steps(env, lambda s: act(s, plan), episode_start(env, key), replan_at, gamma)
        found, path, _ = replan(carry[0], plan_key)
        live = ~carry[1]
        second = (path, found, jnp.int32(replan_at))
        carry, tail = first_episode_steps(env, lambda s: act(s, second), carry, env.cfg.episode_steps - replan_at,
                                          gamma)
        return head[0] + tail[0], head[1] + tail[1], carry[2], live, found

    return jax.jit(jax.vmap(one))(keys, plans, plan_keys)


def receding_episodes(env: E.Env, act, replan, every: int, segment_steps: int, waypoints: int, gamma: float, keys,
                      plans, plan_keys):
    """scripted_baseline.first_episodes' success, collided and closest distance with the policy act(state, plan),
    where each env's plan is its row of `plans` until agent step `every`, and from then on every `every` steps
    replan(state, key, guess)'s path from the state reached, warm-started from where the current path would have
    the arm at the new path's `waypoints` times (the new path padded with its end to the first's length), kept where
    it finds no path; also how many replans found one."""
    period = segment_steps * env.cfg.control_period
    replans = (env.cfg.episode_steps - 1) // every

    def one(key, plan, plan_key):
        carry, record = first_episode_steps(env, lambda s: act(s, plan), episode_start(env, key), every, gamma)

        def segment(c, k):
            carry, plan, record, refound = c
            state = carry[0]
            now = state.episode_length
            ahead = (now + segment_steps * jnp.arange(1, waypoints + 1) - plan[2]) / segment_steps
            guess = jax.vmap(lambda u: path_at(plan[0], u, period)[0])(ahead)
            found, path, _ = replan(state, k, guess)
            path = jnp.concatenate([path, jnp.repeat(path[-1:], plan[0].shape[0] - path.shape[0], axis=0)])
            plan = jax.tree.map(lambda new, old: jnp.where(found, new, old), (path, found, now), plan)
            carry, more = first_episode_steps(env, lambda s: act(s, plan), carry, every, gamma)
            return (carry, plan, tuple(a + b for a, b in zip(record, more)), refound + found), None

        k = jax.random.split(plan_key, replans)
        (carry, _, record, refound), _ = jax.lax.scan(segment, (carry, plan, record, jnp.int32(0)), k)
        return record[0], record[1], carry[2], refound

    return jax.jit(jax.vmap(one))(keys, plans, plan_keys)


def tracking_errors(env: E.Env, act, reference_of, keys, plans) -> dict:
    """Per env and agent step of its first episode: the joint error |reference - phi| after the step to the reference
    that step aimed at, and its part |Z^T (reference - phi)| along the null vector Z (eq. 15) of the coupled ee
    Jacobian, the part that no ee twist commands; the ee's distance from where the plan's first-order base model
    puts it at those angles; `live` false from the step that ends the episode on."""
    arm = env.robot.idx.arm_qpos

    def one(key, plan):
        start = env.reset(key)
        scene = scene_of(env, start)

        def step(carry, _):
            state, ended = carry
            reference = reference_of(state, plan[0], plan[2])[0]
            state = env.step(state, act(state, plan))
            done = ended | state.terminated | state.truncated
            error = reference - state.data.qpos[arm]
            z = C.null_vector(planner.arm_jacobians(env, state.data)[0])
            ee = K.forward_kinematics(env.robot, state.data.qpos)[-1, :3, 3]
            model_gap = jnp.linalg.norm(arm_geometry(env, scene, state.data.qpos[arm])[0] - ee)
            return (state, done), {"error": jnp.linalg.norm(error), "along_z": jnp.abs(z @ error),
                                   "model_gap": model_gap, "live": ~done}

        return jax.lax.scan(step, (start, jnp.array(False)), None, length=env.cfg.episode_steps)[1]

    return {k: np.asarray(v) for k, v in jax.jit(jax.vmap(one))(keys, plans).items()}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--waypoints", type=int, default=8)
    p.add_argument("--iters", type=int, default=200, help="Adam steps per initial guess")
    p.add_argument("--starts", type=int, default=4, help="initial guesses per scene: the start angles, then random")
    p.add_argument("--safe", type=float, default=0.08, help="box clearance (m) below which the path is penalized")
    p.add_argument("--tolerance", type=float, default=0.02, help="a path ending this near the point counts (m)")
    p.add_argument("--segment-steps", type=int, default=8, help="agent steps per segment of the path")
    p.add_argument("--gain", type=float, default=2.0, help="1/s, on the angle error to the reference")
    p.add_argument("--barrier", type=float, default=planner.BARRIER, help="the detour's barrier rate (1/s, > 0)")
    p.add_argument("--barrier-safe", type=float, default=planner.SAFE,
                   help="the clearance (m) the tracker's barrier holds the link points at")
    p.add_argument("--k-lambda", type=float, help="replaces controller.k_lambda, the nullspace gain of eq. (16)")
    p.add_argument("--internal-rate", action="store_true",
                   help="also command the path's self-motion (the env action's 7th entry, the internal motion rate)")
    p.add_argument("--trace", action="store_true", help="also trace the joint error to the path, split along Z")
    p.add_argument("--handover", action="store_true",
                   help="once the path's time is up (from the start where no path was found), the detour "
                        "planner steers the ee from where it is")
    p.add_argument("--replan-at", type=int, metavar="STEP",
                   help="with --handover: at this agent step, plan again from the state reached (where the first "
                        "episode is still on), track that path, then hand over")
    p.add_argument("--replan-waypoints", type=int, default=4,
                   help="waypoints of the path planned at --replan-at or --replan-every")
    p.add_argument("--replan-every", type=int, metavar="STEPS",
                   help="with --handover: plan again every STEPS agent steps from the state reached, warm-started "
                        "from the current path, and track that path (kept where none is found)")
    p.add_argument("--save", help="npz file for the per-scene outcomes (success, collided, found)")
    p.add_argument("--replan-iters", type=int, help="Adam steps per initial guess of the replans (default: --iters)")
    p.add_argument("--replan-starts", type=int, help="initial guesses of the replans, the warm start first "
                                                     "(default: --starts)")
    a = p.parse_args()
    if not a.barrier > 0:
        p.error(f"--barrier {a.barrier}: must be > 0")
    cfg = config_lib.PRESETS["paper"]
    if a.k_lambda is not None:
        cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, k_lambda=a.k_lambda))
    try:
        env = compose.make_env(model.load(cfg.model), cfg, 2)
    except ValueError as e:
        p.error(str(e))
    steps = env.cfg.episode_steps
    if a.replan_at is not None and not (a.handover and not a.trace and 0 < a.replan_at < steps):
        p.error(f"--replan-at {a.replan_at}: needs --handover, no --trace, and a step in 1..{steps - 1} of the episode")
    if a.replan_every is not None and not (a.handover and not a.trace and a.replan_at is None
                                           and 0 < a.replan_every < steps):
        p.error(f"--replan-every {a.replan_every}: needs --handover, no --trace or --replan-at, and 1..{steps - 1} "
                f"steps")
    for name in ("replan_iters", "replan_starts"):
        if (value := getattr(a, name)) is not None and not value >= 1:
            p.error(f"--{name.replace('_', '-')} {value}: must be >= 1")
    if not a.barrier_safe > 0:
        p.error(f"--barrier-safe {a.barrier_safe}: must be > 0")
    if not a.replan_waypoints >= 1:
        p.error(f"--replan-waypoints {a.replan_waypoints}: must be >= 1")
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.envs)
    plan_keys = jax.random.split(jax.random.PRNGKey(a.seed + 1), a.envs)
    plan = path_planner(env, a.waypoints, a.iters, a.starts, a.safe, a.tolerance)
    t0 = time.perf_counter()
    found, paths, _ = jax.block_until_ready(jax.jit(jax.vmap(plan))(jax.jit(jax.vmap(env.reset))(keys), plan_keys))
    seconds = time.perf_counter() - t0
    found = np.asarray(found)
    tracker = path_tracker(env, a.segment_steps, a.gain, a.barrier, a.internal_rate, a.handover, a.barrier_safe)
    first_plans = (paths, found, jnp.zeros(a.envs, jnp.int32))
    replan_keys = jax.random.split(jax.random.PRNGKey(a.seed + 2), a.envs)
    if a.replan_every is not None:
        replan = path_planner(env, a.replan_waypoints, a.replan_iters or a.iters, a.replan_starts or a.starts,
                              a.safe, a.tolerance)
        success, collided, closest, refound = (np.asarray(x) for x in receding_episodes(
            env, tracker, replan, a.replan_every, a.segment_steps, a.replan_waypoints, cfg.td3.gamma, keys,
            first_plans, replan_keys))
    elif a.replan_at is None:
        success, collided, _, closest = (np.asarray(x) for x in first_episodes(
            env, tracker, keys, cfg.td3.gamma, plans=first_plans)[:4])
    else:
        replan = path_planner(env, a.replan_waypoints, a.iters, a.starts, a.safe, a.tolerance)
        success, collided, closest, live, refound = (np.asarray(x) for x in replanned_episodes(
            env, tracker, replan, a.replan_at, cfg.td3.gamma, keys, first_plans, replan_keys))
    outcome = np.where(success, "success", np.where(collided, "collision", "timeout"))
    rates = {o: round(float(np.mean(outcome == o)), 3) for o in ("success", "collision", "timeout")}
    table = {f: {o: int(np.sum((found == f) & (outcome == o))) for o in rates} for f in (True, False)}
    print(f"{a.envs} first task-2 scenes, seed {a.seed} ({device_name()}), {a.waypoints} waypoints, {a.starts} "
          f"starts x {a.iters} Adam steps: {found.sum()} collision-free paths found (planning {seconds:.0f} s, "
          f"compile included)")
    print(f"tracked at {a.segment_steps} steps per segment, gain {a.gain}, barrier {a.barrier}: "
          + ", ".join(f"{o} {r}" for o, r in rates.items()))
    for f, row in table.items():
        print(f"  {'with' if f else 'without'} a path: " + ", ".join(f"{o} {n}" for o, n in row.items()))
    if a.replan_at is not None:
        print(f"  replanned at step {a.replan_at} ({a.replan_waypoints} waypoints) in the {live.sum()} episodes "
              f"still on: {(live & refound).sum()} paths found")
        for f in (True, False):
            print(f"    {'with' if f else 'without'} a second path: " + ", ".join(
                f"{o} {int(np.sum(live & (refound == f) & (outcome == o)))}" for o in rates))
    if a.replan_every is not None:
        print(f"  replanned every {a.replan_every} steps ({a.replan_waypoints} waypoints, warm-started): a path found "
              f"in {refound.sum()} of {a.envs * ((steps - 1) // a.replan_every)} replans")
    timeouts = outcome == "timeout"
    if timeouts.any():
        print(f"  timeouts' closest approach to the capture point (10/50/90th percentile): "
              f"{np.percentile(closest[timeouts], [10, 50, 90]).round(3).tolist()} m")
    if a.trace:
        r = tracking_errors(env, tracker, path_reference(env, a.segment_steps), keys, first_plans)
        error = np.where(r["live"], r["error"], 0.0)
        worst = np.argmax(error, axis=1)
        last = np.maximum(np.sum(r["live"], axis=1) - 1, 0)  # the last step before the episode's end
        share = r["along_z"][np.arange(a.envs), worst] / np.maximum(error.max(axis=1), 1e-12)
        every = (r["along_z"] / np.maximum(r["error"], 1e-12))[r["live"] & (r["error"] > 0.05) & found[:, None]]
        print(f"  joint error to the path, with a path (median over envs): its largest in the episode (rad), and "
              f"the share of it along Z; all steps with an error over 0.05 rad: median share "
              f"{np.median(every):.2f} of {every.size}")
        for o in rates:
            group = found & (outcome == o)
            if group.any():
                print(f"    {o} ({group.sum()}): {np.median(error.max(axis=1)[group]):.3f} rad, "
                      f"share along Z {np.median(share[group]):.2f}; the ee's distance from the base model's ee "
                      f"at the end {np.median(r['model_gap'][np.arange(a.envs), last][group]):.3f} m")
    if a.save:
        np.savez(a.save, success=success, collided=collided, found=found)
    print(json.dumps({"device": device_name(), "envs": a.envs, "seed": a.seed, "waypoints": a.waypoints,
                      "iters": a.iters, "starts": a.starts, "safe": a.safe, "segment_steps": a.segment_steps,
                      "gain": a.gain, "barrier": a.barrier, "barrier_safe": a.barrier_safe,
                      "k_lambda": cfg.controller.k_lambda, "internal_rate": a.internal_rate, "handover": a.handover,
                      "replan_at": a.replan_at,
                      "replan_waypoints": a.replan_waypoints, "replan_every": a.replan_every,
                      "replan_iters": a.replan_iters, "replan_starts": a.replan_starts,
                      "paths_found": int(found.sum()),
                      "planning_s": round(seconds),
                      **rates, "by_path": {str(f): row for f, row in table.items()}}))


if __name__ == "__main__":
    main()
