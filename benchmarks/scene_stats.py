"""How a config's task-2 scenes obscure the straight path, and whether task 1 covers them (mjx_debris/scenes.py).

Usage: python -m benchmarks.scene_stats [--preset paper] [--resets 1024] [--task1-resets 4096] [--seed 0]
Draws env resets of both tasks (geometry only, no physics) and prints the figures, then one JSON line.
"""

import argparse
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax

from mjx_debris import config as config_lib
from mjx_debris import env as env_lib
from mjx_debris import model, scenes


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="paper", choices=sorted(config_lib.PRESETS))
    p.add_argument("--resets", type=int, default=1024, help="task-2 resets")
    p.add_argument("--task1-resets", type=int, default=4096)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    cfg = config_lib.PRESETS[a.preset]
    robot = model.load(cfg.model)
    env1, env2 = (env_lib.make_env(robot, cfg.env, cfg.controller, t) for t in (1, 2))
    k1, k2 = jax.random.split(jax.random.PRNGKey(a.seed))
    task1, task2 = scenes.resets(env1, k1, a.task1_resets), scenes.resets(env2, k2, a.resets)
    result = {"preset": a.preset, "family": cfg.env.task.family, "seed": a.seed,
              "obstruction": scenes.obstruction(env2, task2), "support": scenes.support(task1, task2)}
    o, s = result["obstruction"], result["support"]
    print(f"{a.preset} ({cfg.env.task.family} scenes), {o['scenes']} task-2 resets, {s['task1_resets']} task-1:")
    print(f"  valid placements {o['valid']:.1%}; of those, the straight segment start ee -> point passes through "
          f"the box in {o['through']:.1%}, within {scenes.NEAR * 100:.0f} cm of it in {o['within_near']:.1%}; "
          f"median share inside {o['median_inside']:.1%}; start ee in front of the capture face "
          f"{o['start_in_front_of_face']:.1%}")
    print(f"  task-2 points within {scenes.NEAR * 100:.0f} cm of a task-1 point: {s['points_near_task1']:.1%}; "
          f"task-2 start distances {s['start_distance_task2'][0]:.2f}-{s['start_distance_task2'][1]:.2f} m inside "
          f"task 1's {s['start_distance_task1'][0]:.2f}-{s['start_distance_task1'][1]:.2f} m: "
          f"{s['start_distances_inside']:.1%}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
