"""Which way round the debris box do the task-2 critics and actor point, at task-2 starts?

Usage: python -m benchmarks.obstacle_critic_probe RUN_DIR [--step N] [--starts 256] [--seed-index 0]
RUN_DIR is a train.py output; --step picks a task-2 checkpoint (default: the latest). For `--starts` fresh task-2
starts it compares two actions of benchmarks/scripted_baseline.py: the straight line at the capture point and
the detour planner's (default settings). The oracle is one agent step of the env: which of the two leaves the arm
farther from the box (the obstacle distance of eq. (38)). It reports how often min(Q_o1, Q_o2), min(Q_c1, Q_c2)
and eq. (41)'s alpha_c Q_c + alpha_o Q_o prefer the action the oracle prefers, and the cosine of the actor's
linear twist with each of the two. Prints a summary line and, last, one JSON line.
"""

import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.probe_cli import load_agent, probe_parser
from benchmarks.scripted_baseline import detour_policy, straight_line_policy
from mjx_debris import env as E
from mjx_debris import model, networks


def probe(agent, env: E.Env, alpha_c: float, alpha_o: float, starts: int) -> dict:
    straight, detour = straight_line_policy(env, gain=2.0), detour_policy(env, gain=2.0, margin=0.12, link_push=2.0)

    def one(state):
        a_line, a_round = straight(state), detour(state)
        q = lambda net, params, obs, a: jnp.min(networks.apply_twin(net, params, obs, a), axis=0)
        q_o = lambda a: q(agent.obstacle_net, agent.obstacle.params, state.obs_o, a)
        q_c = lambda a: q(agent.capture_net, agent.capture.params, state.obs_c, a)
        clear = lambda a: env.step(state, a).metrics["obstacle_distance"]
        round_is_safer = clear(a_round) > clear(a_line)
        actor = agent.actor_net.apply(agent.actor_params, jnp.concatenate([state.obs_c, state.obs_o]))
        cosine = lambda a, b: a[:3] @ b[:3] / jnp.maximum(jnp.linalg.norm(a[:3]) * jnp.linalg.norm(b[:3]), 1e-9)
        prefers_round = lambda value: value(a_round) > value(a_line)
        return (round_is_safer, prefers_round(q_o), prefers_round(q_c),
                prefers_round(lambda a: alpha_c * q_c(a) + alpha_o * q_o(a)), cosine(actor, a_line),
                cosine(actor, a_round), cosine(a_line, a_round))

    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(3), starts))
    safer, q_o, q_c, objective, actor_line, actor_round, line_round = map(np.asarray, jax.jit(jax.vmap(one))(states))
    agree = lambda prefers: float(np.mean(prefers == safer))
    return {"starts": starts, "detour_safer_after_one_step": float(np.mean(safer)),
            "obstacle_critic_agrees": agree(q_o), "capture_critic_agrees": agree(q_c),
            "objective_agrees": agree(objective),
            "objective_prefers_detour": float(np.mean(objective)),
            "actor_cos_straight_median": float(np.median(actor_line)),
            "actor_cos_detour_median": float(np.median(actor_round)),
            "straight_detour_cos_median": float(np.median(line_round))}


def main():
    a = probe_parser(__doc__).parse_args()
    cfg, step, agent = load_agent(a, task=2)
    env = E.make_env(model.load(cfg.model), cfg.env, cfg.controller, 2)
    r = probe(agent, env, cfg.td3.alpha_c, cfg.td3.alpha_o, a.starts)
    print(f"task 2 starts ({a.starts}): the detour action leaves the arm farther from the box after one step in "
          f"{r['detour_safer_after_one_step']:.2f}; agreeing with that: Q_o {r['obstacle_critic_agrees']:.2f}, "
          f"Q_c {r['capture_critic_agrees']:.2f}, eq. (41) objective {r['objective_agrees']:.2f} (prefers the detour "
          f"in {r['objective_prefers_detour']:.2f}); actor: median cos {r['actor_cos_straight_median']:.2f} with the "
          f"straight line, {r['actor_cos_detour_median']:.2f} with the detour (the two: "
          f"{r['straight_detour_cos_median']:.2f})")
    print(json.dumps({"run": str(a.run_dir), "step": step, "seed_index": a.seed_index, **r}))


if __name__ == "__main__":
    main()
