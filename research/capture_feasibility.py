"""Does a collision-free capture configuration exist? For the first task-2 scene of each env (the paper preset's
scenes, the same keys as research/scripted_baseline.py), a multi-start SLSQP search (SciPy) for arm angles within
the joint limits that put the ee on the capture point with every link point of eq. (33) more than k_o5 + `margin`
from every surface point of eq. (32) (the collision test of eq. (38) that ends an episode). The base moves with
the arm as the first-order zero-momentum coupling of eqs. (4)-(5) from the start (`kinematics.coupled_qpos`).
Only the end configuration is searched, not a path to it: a scene with none is out of every policy's reach, a
scene with one may still be. As a lower bound on the paths, it also checks the straight line in joint space from the
start angles to the configuration found.

Prints how many scenes have such a configuration, and next to it the detour planner's outcome per scene.
Usage: python -m research.capture_feasibility [--envs 256] [--seed 0] [--starts 24] [--margin 0.01]
       [--box-beyond-ee --reach-radius 0.75]
"""

import argparse
import dataclasses
import json
import time

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np
from scipy import optimize

from benchmarks.common import device_name
from research.scripted_baseline import first_episodes
from mjx_debris import config as config_lib
from mjx_debris import compose
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import model
from mjx_debris import planner
from mjx_debris import tasks


def scene_of(env: E.Env, state: E.State) -> dict:
    """What the search needs of one env's first scene: the start qpos, its coupling J_bm of eqs. (4)-(5), the capture
    point and the surface points of eq. (32)."""
    t = state.task
    return {"qpos": state.data.qpos, "j_bm": K.coupling_jacobian(env.robot, state.data), "capture": t.capture_pos,
            "surface": tasks.surface_points(t.debris_pos, t.debris_quat, env.offsets)}


def arm_geometry(env: E.Env, scene: dict, phi: jnp.ndarray):
    """The ee position and the link points of eq. (33) (7 n_L, 3) with the arm at angles phi, the base moved by the
    scene's first-order coupling (`kinematics.coupled_qpos`)."""
    frames = K.forward_kinematics(env.robot, K.coupled_qpos(env.robot, scene["qpos"], scene["j_bm"], phi))
    return frames[-1, :3, 3], E.link_points(frames[:, :3, 3], env.cfg.n_l)


def capture_problem(env: E.Env, margin: float):
    """Jitted functions of (one scene, arm angles): (distance^2 to the capture point, its gradient), and the
    clearances of eq. (38) less k_o5 + margin (7 n_L x n_o) with their Jacobian."""

    def distance2(scene, phi):
        return jnp.sum((arm_geometry(env, scene, phi)[0] - scene["capture"]) ** 2)

    def clearances(scene, phi):
        return (E.pairwise_distances(arm_geometry(env, scene, phi)[1], scene["surface"]) - env.cfg.k_o5
                - margin).reshape(-1)

    return (jax.jit(jax.value_and_grad(distance2, argnums=1)), jax.jit(clearances),
            jax.jit(jax.jacfwd(clearances, argnums=1)))


def search(problem, scene: dict, starts: np.ndarray, bounds, tolerance: float):
    """The best end configuration from the starts for one env: (distance to the capture point, min clearance
    less k_o5 + margin), the index of the start that reached `tolerance` of the point (-1: none; it stops at the
    first such start) and its arm angles."""
    value_grad, clear, clear_jac = problem
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    fun = lambda x: tuple(np.asarray(v, np.float64) for v in value_grad(scene, f32(x)))  # noqa: E731
    constraint = {"type": "ineq", "fun": lambda x: np.asarray(clear(scene, f32(x)), np.float64),
                  "jac": lambda x: np.asarray(clear_jac(scene, f32(x)), np.float64)}
    best, end = (np.inf, -np.inf), starts[0]
    for n, phi0 in enumerate(starts):
        r = optimize.minimize(fun, phi0, jac=True, method="SLSQP", bounds=bounds, constraints=[constraint],
                              options={"maxiter": 200})
        dist, gap = float(np.sqrt(r.fun)), float(np.min(clear(scene, f32(r.x))))
        if gap >= -1e-4 and dist < best[0]:
            best, end = (dist, gap), r.x
        if best[0] <= tolerance:
            return best, n, end
    return best, -1, end


def straight_path_clearance(problem, scene: dict, start: np.ndarray, end: np.ndarray, points: int = 64) -> float:
    """The least clearance (less k_o5 + margin) along the straight line in joint space from start to end."""
    path = start + np.linspace(0.0, 1.0, points)[:, None] * (end - start)
    clear = jax.vmap(problem[1], (None, 0))(scene, jnp.asarray(path, jnp.float32))
    return float(jnp.min(clear))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--starts", type=int, default=24, help="SLSQP starts per scene: the start angles, then random")
    p.add_argument("--margin", type=float, default=0.01, help="clearance beyond k_o5 the end configuration keeps (m)")
    p.add_argument("--tolerance", type=float, default=0.02, help="an end configuration this near the point counts (m)")
    p.add_argument("--reach-radius", type=float, help="replaces env.task.reach_radius (m)")
    p.add_argument("--box-beyond-ee", action="store_true", help="turns on env.task.box_beyond_ee")
    a = p.parse_args()
    cfg = config_lib.PRESETS["paper"]
    geometry = {"box_beyond_ee": True} if a.box_beyond_ee else {}
    geometry |= {"reach_radius": a.reach_radius} if a.reach_radius is not None else {}
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, task=dataclasses.replace(cfg.env.task, **geometry)))
    env = compose.make_env(model.load(cfg.model), cfg, 2)
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.envs)
    states = jax.jit(jax.vmap(env.reset))(keys)
    success, collided = (np.asarray(x, bool) for x in first_episodes(env, planner.detour(env), keys, cfg.td3.gamma)[:2])
    lower, upper = np.asarray(env.robot.joint_lower, np.float64), np.asarray(env.robot.joint_upper, np.float64)
    bounds = list(zip(lower, upper))
    rng = np.random.default_rng(a.seed)
    problem = capture_problem(env, a.margin)
    best, solved_from, path_clear = np.zeros((a.envs, 2)), np.full(a.envs, -1), np.full(a.envs, -np.inf)
    scenes = jax.jit(jax.vmap(lambda s: scene_of(env, s)))(states)
    scenes = [jax.tree.map(lambda x: x[i], scenes) for i in range(a.envs)]
    t0 = time.perf_counter()
    for i in range(a.envs):
        start = np.asarray(scenes[i]["qpos"][env.robot.idx.arm_qpos], np.float64)
        starts = np.concatenate([start[None], rng.uniform(lower, upper, (a.starts - 1, len(lower)))])
        best[i], solved_from[i], end = search(problem, scenes[i], starts, bounds, a.tolerance)
        path_clear[i] = straight_path_clearance(problem, scenes[i], start, end)
    seconds = time.perf_counter() - t0
    feasible = best[:, 0] <= a.tolerance
    straight = feasible & (path_clear >= 0.0)
    blocked = np.asarray(states.task.blocked, bool)
    outcome = np.where(success, "success", np.where(collided, "collision", "timeout"))
    table = {f: {o: int(np.sum((feasible == f) & (outcome == o))) for o in ("success", "collision", "timeout")}
             for f in (True, False)}
    print(f"{a.envs} first task-2 scenes, seed {a.seed} ({device_name()}), {a.starts} starts, margin {a.margin} m: "
          f"{feasible.sum()} with a collision-free capture configuration within {a.tolerance} m "
          f"({np.sum(~blocked)} scenes without a valid placement; search {seconds:.0f} s)")
    print(f"  found from the start angles: {np.sum(solved_from == 0)}, from a random start: {np.sum(solved_from > 0)}")
    for f, row in table.items():
        print(f"  {'with' if f else 'without'} one: detour planner " + ", ".join(f"{o} {n}" for o, n in row.items()))
    print(f"  reached from the start by a straight line in joint space that keeps the clearance: {straight.sum()}; "
          f"of those the planner " + ", ".join(f"{o} {np.sum(straight & (outcome == o))}"
                                              for o in ("success", "collision", "timeout")))
    if (~feasible).any():
        print(f"  nearest collision-free approach where none (10/50/90th percentile, inf: no collision-free end): "
              f"{np.percentile(best[~feasible, 0], [10, 50, 90]).round(3).tolist()} m")
    print(json.dumps({"device": device_name(), "envs": a.envs, "seed": a.seed, "starts": a.starts, "margin": a.margin,
                      "tolerance": a.tolerance, "feasible": int(feasible.sum()),
                      "from_start_angles": int(np.sum(solved_from == 0)), "straight_joint_path": int(straight.sum()),
                      "search_s": round(seconds),
                      "planner_by_feasibility": {str(f): row for f, row in table.items()}}))


if __name__ == "__main__":
    main()
