"""Does the task-1 capture critic, frozen for task 2, point the ee at the capture point in task-2 states?

Usage: python -m research.critic_transfer RUN_DIR [--step N] [--starts 256] [--actions 1024] [--seed-index 0]
RUN_DIR is a train.py output; --step picks a checkpoint taken at the end of task 1 (default: the latest). For
`--starts` fresh episode starts of each task: the best of `--actions` random actions under min(Q_c1, Q_c2) and
the task-1 actor's action, each as the cosine between its linear twist and the ee-frame direction to the capture
point; and how often Q_c prefers the straight-line action of research/scripted_baseline.py to its opposite.
Task 2 is probed twice: with theta_tar (s_c[32:35]) following the capture frame
(`EnvConfig.observe_capture_orientation=True`) and showing task 1's identity frame (False, the default).
In task 2 the new actor learns its capture term only from this frozen critic (eq. 41), so it should point at
the target there as it does in task 1. Prints a line per task and, last, one JSON line.
"""

import dataclasses
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np

from research.probe_cli import linear_cosine, load_agent, min_q, probe_parser
from mjx_debris import env as E
from mjx_debris import kinematics as K, model, planner


def probe(agent, env: E.Env, starts: int, actions: jnp.ndarray) -> dict:
    straight = planner.straight_line(env)

    def one(state):
        ee = K.forward_kinematics(env.robot, state.data.qpos)[-1]
        to_target = ee[:3, :3].T @ (state.task.capture_pos - ee[:3, 3])
        cosine = lambda a: linear_cosine(a, to_target)
        q = lambda obs, a: min_q(agent.capture_net, agent.capture.params, obs, a)
        best = actions[jnp.argmax(q(jnp.broadcast_to(state.obs_c, (len(actions), state.obs_c.size)), actions))]
        a_line = straight(state)
        return (cosine(best), cosine(agent.actor_net.apply(agent.actor_params, state.obs_c)),
                q(state.obs_c, a_line) > q(state.obs_c, -a_line), jnp.linalg.norm(to_target))

    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(3), starts))
    best, actor, prefers, distance = map(np.asarray, jax.jit(jax.vmap(one))(states))
    return {"task": env.task, "task1_theta_tar": not env.cfg.observe_capture_orientation,
            "distance_median_m": float(np.median(distance)),
            "distance_range_m": [float(distance.min()), float(distance.max())],
            "critic_best_cos_median": float(np.median(best)), "critic_best_cos_above_half": float(np.mean(best > 0.5)),
            "actor_cos_median": float(np.median(actor)), "actor_cos_above_half": float(np.mean(actor > 0.5)),
            "critic_prefers_straight_line": float(np.mean(prefers))}


def main():
    p = probe_parser(__doc__)
    p.add_argument("--actions", type=int, default=1024)
    a = p.parse_args()
    cfg, step, agent = load_agent(a, task=1)
    robot = model.load(cfg.model)
    actions = jax.random.uniform(jax.random.PRNGKey(7), (a.actions, 6), minval=-1.0, maxval=1.0)
    shown, hidden = (dataclasses.replace(cfg.env, observe_capture_orientation=v) for v in (True, False))
    envs = [E.make_env(robot, cfg.env, cfg.controller, 1), E.make_env(robot, shown, cfg.controller, 2),
            E.make_env(robot, hidden, cfg.controller, 2)]
    rows = [probe(agent, env, a.starts, actions) for env in envs]
    for r in rows:
        label = " with task 1's theta_tar" if r["task1_theta_tar"] else ""
        print(f"task {r['task']} starts{label} ({a.starts}): distance to target median {r['distance_median_m']:.3f} m "
              f"({r['distance_range_m'][0]:.2f}-{r['distance_range_m'][1]:.2f}); best action under Q_c: median cos "
              f"{r['critic_best_cos_median']:.2f}, cos > 0.5 in {r['critic_best_cos_above_half']:.2f}; task-1 actor: "
              f"median cos {r['actor_cos_median']:.2f}, > 0.5 in {r['actor_cos_above_half']:.2f}; Q_c prefers the "
              f"straight line to its opposite in {r['critic_prefers_straight_line']:.2f}")
    print(json.dumps({"run": str(a.run_dir), "step": step, "seed_index": a.seed_index, "results": rows}))


if __name__ == "__main__":
    main()
