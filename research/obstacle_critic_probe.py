"""Which way round the debris box do the task-2 critics and actor point, at task-2 starts?

Usage: python -m research.obstacle_critic_probe RUN_DIR [--step N] [--starts 256] [--seed-index 0] [--min-gap 1e-3]
RUN_DIR is a train.py output; --step picks a task-2 checkpoint (default: the latest). For `--starts` fresh task-2
starts it compares two actions of mjx_debris.planner (default settings): the straight line at the capture point and
the detour planner's. The oracle is one agent step of the env: which of the two leaves the arm farther from the box
(the obstacle distance of eq. (38)). It decides only where the two distances differ by at least --min-gap (default
1 mm): in about a quarter of the starts they agree to 0.1 mm, and float rounding alone flips those. Over the decided
starts it reports how often min(Q_o1, Q_o2), min(Q_c1, Q_c2) and eq. (41)'s alpha_c Q_c + alpha_o Q_o prefer the
action the oracle prefers; over all starts, the cosine of the actor's linear twist with each of the two. Prints a
summary line and, last, one JSON line.
"""

import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np

from research.probe_cli import linear_cosine as cosine, load_agent, min_q, probe_parser
from mjx_debris import compose
from mjx_debris import env as E
from mjx_debris import model, planner, td3


def probe(agent, env: E.Env, td3_cfg: td3.TD3Config, starts: int, min_gap: float) -> dict:
    straight, detour = planner.straight_line(env), planner.detour(env)

    def one(state):
        a_line, a_round = straight(state), detour(state)
        obs_o = td3.obstacle_input(td3_cfg, state.obs_c, state.obs_o)
        q_o = lambda a: min_q(agent.obstacle_net, agent.obstacle.params, obs_o, a)
        q_c = lambda a: min_q(agent.capture_net, agent.capture.params, state.obs_c, a)
        clear = lambda a: env.step(state, a).metrics["obstacle_distance"]
        gap = clear(a_round) - clear(a_line)  # > 0: the detour is safer
        actor = agent.actor_net.apply(agent.actor_params, jnp.concatenate([state.obs_c, state.obs_o]))
        prefers_round = lambda value: value(a_round) > value(a_line)
        return (gap, prefers_round(q_o), prefers_round(q_c),
                prefers_round(lambda a: td3_cfg.alpha_c * q_c(a) + td3_cfg.alpha_o * q_o(a)), cosine(actor, a_line),
                cosine(actor, a_round), cosine(a_line, a_round))

    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(3), starts))
    gap, q_o, q_c, objective, actor_line, actor_round, line_round = map(np.asarray, jax.jit(jax.vmap(one))(states))
    decided = np.abs(gap) >= min_gap
    agree = lambda prefers: float(np.mean(prefers[decided] == (gap[decided] > 0)))
    return {"starts": starts, "min_gap_m": min_gap, "decided": float(np.mean(decided)),
            "detour_safer_after_one_step": float(np.mean(gap[decided] > 0)),
            "obstacle_critic_agrees": agree(q_o), "capture_critic_agrees": agree(q_c),
            "objective_agrees": agree(objective),
            "objective_prefers_detour": float(np.mean(objective)),
            "actor_cos_straight_median": float(np.median(actor_line)),
            "actor_cos_detour_median": float(np.median(actor_round)),
            "straight_detour_cos_median": float(np.median(line_round))}


def main():
    p = probe_parser(__doc__)
    p.add_argument("--min-gap", type=float, default=1e-3,
                   help="m: the oracle decides only where the two distances differ by this much")
    a = p.parse_args()
    cfg, step, agent = load_agent(a, task=2)
    env = compose.make_env(model.load(cfg.model), cfg, 2)
    r = probe(agent, env, cfg.td3, a.starts, a.min_gap)
    print(f"task 2 starts ({a.starts}; decided by >= {a.min_gap} m: {r['decided']:.2f}): the detour action leaves "
          f"the arm farther from the box after one step in {r['detour_safer_after_one_step']:.2f}; agreeing with "
          f"that: Q_o {r['obstacle_critic_agrees']:.2f}, "
          f"Q_c {r['capture_critic_agrees']:.2f}, eq. (41) objective {r['objective_agrees']:.2f} (prefers the detour "
          f"in {r['objective_prefers_detour']:.2f}); actor: median cos {r['actor_cos_straight_median']:.2f} with the "
          f"straight line, {r['actor_cos_detour_median']:.2f} with the detour (the two: "
          f"{r['straight_detour_cos_median']:.2f})")
    print(json.dumps({"run": str(a.run_dir), "step": step, "seed_index": a.seed_index, **r}))


if __name__ == "__main__":
    main()
