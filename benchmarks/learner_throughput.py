"""Learner throughput: TD3 gradient updates/s at the paper's network sizes against a bare MLP update.

Usage: python -m benchmarks.learner_throughput --batch 256 1024 4096 8192 [--task 1|2] [--updates 50]
For each minibatch size, in one run on one device: `td3.update` (task 1: actor + capture pair; task 2: actor +
frozen capture pair + obstacle pair, s_o of the default env) in a lax.scan of `--updates` calls, and the
ceiling: one forward + backward + Adam step of the same networks (actor, twin capture critics and, in task 2,
twin obstacle critics) on a plain regression loss, same batch, same scan. Prints a line per batch as it is
measured and, last, one JSON line.
"""

import argparse
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import optax

from benchmarks.common import compile_all, device_name, device_turn, time_compiled
from mjx_debris import env as E
from mjx_debris import td3
from mjx_debris.networks import Actor, Critic, apply_twin, init_twin

ACTION_DIM = 6


def random_batch(key, n, obs_c_dim, obs_o_dim):
    ks = jax.random.split(key, 6)
    return td3.Transition(
        obs_c=jax.random.normal(ks[0], (n, obs_c_dim)), obs_o=jax.random.normal(ks[1], (n, obs_o_dim)),
        action=jax.random.uniform(ks[2], (n, ACTION_DIM), minval=-1, maxval=1),
        reward_c=jax.random.normal(ks[3], (n,)), reward_o=jax.random.normal(ks[4], (n,)),
        next_obs_c=jax.random.normal(ks[5], (n, obs_c_dim)), next_obs_o=jax.random.normal(ks[1], (n, obs_o_dim)),
        discount=jnp.ones((n,)))


def td3_loop(cfg, task, updates):
    def run(state, batch, key):
        def body(s, k):
            return td3.update(s, batch, k, cfg, train_capture=task == 1, use_obstacle=task == 2)[0], None
        return jax.lax.scan(body, state, jax.random.split(key, updates))[0]
    return jax.jit(run)


def bare_loop(cfg, task, obs_c_dim, obs_o_dim, updates):
    """Forward + backward + Adam of the same networks on a regression loss: the ceiling."""
    actor, capture, obstacle = Actor(cfg.actor_hidden, ACTION_DIM), Critic(cfg.capture_hidden), Critic(cfg.obstacle_hidden)
    actor_in = obs_c_dim + (obs_o_dim if task == 2 else 0)

    def init(key):
        ka, kc, ko = jax.random.split(key, 3)
        p = {"actor": actor.init(ka, jnp.zeros((1, actor_in))),
             "capture": init_twin(capture, kc, jnp.zeros((1, obs_c_dim)), jnp.zeros((1, ACTION_DIM)))}
        if task == 2:
            p["obstacle"] = init_twin(obstacle, ko, jnp.zeros((1, obs_o_dim)), jnp.zeros((1, ACTION_DIM)))
        return p

    opt = optax.adam(1e-3)

    def loss(p, b):
        x = jnp.concatenate([b.obs_c, b.obs_o], -1) if task == 2 else b.obs_c
        out = jnp.mean((actor.apply(p["actor"], x) - b.action) ** 2)
        out += jnp.mean((apply_twin(capture, p["capture"], b.obs_c, b.action) - b.reward_c) ** 2)
        if task == 2:
            out += jnp.mean((apply_twin(obstacle, p["obstacle"], b.obs_o, b.action) - b.reward_o) ** 2)
        return out

    def run(carry, batch):
        def body(c, _):
            p, s = c
            g = jax.grad(loss)(p, batch)
            u, s = opt.update(g, s, p)
            return (optax.apply_updates(p, u), s), None
        return jax.lax.scan(body, carry, None, length=updates)[0]

    return init, opt, jax.jit(run)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[256, 1024, 4096, 8192])
    p.add_argument("--task", type=int, default=2, choices=(1, 2))
    p.add_argument("--updates", type=int, default=50, help="updates per timed call")
    a = p.parse_args()
    cfg = td3.TD3Config()
    obs_c_dim = E.OBS_C_SIZE
    obs_o_dim = E.obs_o_size(E.EnvConfig()) if a.task == 2 else 0
    key = jax.random.PRNGKey(0)
    state = td3.init(key, cfg, obs_c_dim, obs_o_dim, ACTION_DIM, use_obstacle=a.task == 2)
    loop = td3_loop(cfg, a.task, a.updates)
    init, opt, bare = bare_loop(cfg, a.task, obs_c_dim, obs_o_dim, a.updates)
    params = init(key)
    carry = (params, opt.init(params))
    rows = []
    print(f"{device_name()}, task {a.task}, actor {cfg.actor_hidden}, capture {cfg.capture_hidden}, obstacle "
          f"{cfg.obstacle_hidden}, {a.updates} updates per call", flush=True)
    batches = {n: random_batch(key, n, obs_c_dim, obs_o_dim) for n in a.batch}
    compiled = compile_all({**{("td3", n): (loop, (state, b, key)) for n, b in batches.items()},
                            **{("bare", n): (bare, (carry, b)) for n, b in batches.items()}})
    with device_turn():
        for n, batch in batches.items():
            rate = a.updates / time_compiled(compiled["td3", n], state, batch, key)
            ceiling = a.updates / time_compiled(compiled["bare", n], carry, batch)
            rows.append({"batch": n, "updates_per_s": rate, "bare_updates_per_s": ceiling, "ratio": rate / ceiling})
            print(f"batch {n:>6}: td3.update {rate:>9,.0f}/s  bare MLP update {ceiling:>9,.0f}/s  "
                  f"ratio {rate / ceiling:.2f}", flush=True)
    print(json.dumps({"device": device_name(), "task": a.task, "updates": a.updates, "results": rows}))


if __name__ == "__main__":
    main()
