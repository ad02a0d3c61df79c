"""Along the deterministic task-2 episodes of a saved actor: where do the actor and the two critic parts of eq. (41)
point, step by step?

Usage: python -m research.critic_gradient_probe RUN_DIR [--step N] [--starts 32] [--seed-index 0]
RUN_DIR is a train.py output; --step picks a task-2 checkpoint (default: the latest). From `--starts` fresh task-2
starts the actor acts without noise. At chosen steps, over the episodes still running, it prints the medians of: the
distance to the capture point and the obstacle distance of eq. (38); the norm of the actor's linear twist and its
cosine with the straight line's (mjx_debris.planner); and, for the gradients of alpha_c min(Q_c1, Q_c2) and
alpha_o min(Q_o1, Q_o2) with respect to the action at the actor's action (the two parts of the actor's gradient,
eq. 41), their linear parts' cosines with the straight line and their norms. Last, one JSON line.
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

REPORT_STEPS = (1, 2, 5, 10, 20, 40, 80)


def rollouts(agent, env: E.Env, td3_cfg: td3.TD3Config, keys) -> dict:
    """Per start and step: the quantities of the module docstring and whether the episode had already ended."""
    straight = planner.straight_line(env)

    def one(key):
        def step(carry, _):
            state, ended = carry
            action = agent.actor_net.apply(agent.actor_params, jnp.concatenate([state.obs_c, state.obs_o]))
            line = straight(state)
            obs_o = td3.obstacle_input(td3_cfg, state.obs_c, state.obs_o)
            q_c = lambda a: min_q(agent.capture_net, agent.capture.params, state.obs_c, a)
            q_o = lambda a: min_q(agent.obstacle_net, agent.obstacle.params, obs_o, a)
            grad_c = td3_cfg.alpha_c * jax.grad(q_c)(action)
            grad_o = td3_cfg.alpha_o * jax.grad(q_o)(action)
            row = {"distance": state.metrics["distance"], "obstacle_distance": state.metrics["obstacle_distance"],
                   "actor_norm": jnp.linalg.norm(action[:3]), "actor_cos": cosine(action, line),
                   "capture_grad_cos": cosine(grad_c, line), "obstacle_grad_cos": cosine(grad_o, line),
                   "capture_grad_norm": jnp.linalg.norm(grad_c[:3]), "obstacle_grad_norm": jnp.linalg.norm(grad_o[:3]),
                   "ended": ended}
            state = env.step(state, action)
            return (state, ended | state.terminated | state.truncated), row

        return jax.lax.scan(step, (env.reset(key), jnp.array(False)), None, length=env.cfg.episode_steps)[1]

    return {k: np.asarray(v) for k, v in jax.jit(jax.vmap(one))(keys).items()}


def main():
    p = probe_parser(__doc__)
    p.set_defaults(starts=32)
    a = p.parse_args()
    cfg, step, agent = load_agent(a, task=2)
    env = compose.make_env(model.load(cfg.model), cfg, 2)
    r = rollouts(agent, env, cfg.td3, jax.random.split(jax.random.PRNGKey(5), a.starts))
    fields = [k for k in r if k != "ended"]
    rows = []
    for t in (t for t in REPORT_STEPS if t < env.cfg.episode_steps):
        running = ~r["ended"][:, t]
        if running.any():
            rows.append({"step": t, "running": int(running.sum()),
                         **{k: float(np.median(r[k][running, t])) for k in fields}})
    print(f"task 2, checkpoint {step}, {a.starts} deterministic episodes (medians over those still running):")
    print("step running distance obstacle |a_lin| cos(a, line) cos(grad_c, line) cos(grad_o, line) |grad_c| |grad_o|")
    for w in rows:
        print(f"{w['step']:4d} {w['running']:7d} {w['distance']:8.3f} {w['obstacle_distance']:8.3f} "
              f"{w['actor_norm']:7.2f} {w['actor_cos']:12.2f} {w['capture_grad_cos']:17.2f} "
              f"{w['obstacle_grad_cos']:17.2f} {w['capture_grad_norm']:8.2f} {w['obstacle_grad_norm']:8.2f}")
    print(json.dumps({"run": str(a.run_dir), "step": step, "seed_index": a.seed_index, "starts": a.starts,
                      "rows": rows}))


if __name__ == "__main__":
    main()
