"""Learner throughput: TD3 gradient updates/s at the paper's network sizes against a bare MLP update.

Usage: python -m benchmarks.learner_throughput --batch 256 1024 4096 8192 [--task 1|2] [--updates 50]
For each minibatch size, in one run on one device, `--updates` calls of `td3.update` (task 1: actor + capture pair;
task 2: actor + frozen capture pair + obstacle pair, s_o of the default env) in a lax.scan, two ways:
  blocks   as `training.Task.learn_step` runs them: blocks of policy_delay calls with a static actor phase
           (critic-only calls, then one that also steps the actor and the targets); the td3.update rate
  cond     one call per scan step, its actor phase a lax.cond on the step counter
and the ceiling: one forward + backward + Adam step of the same networks (actor, twin capture critics and, in
task 2, twin obstacle critics) on a plain regression loss, same batch, same scan. Prints a line per batch as it
is measured and, last, one JSON line.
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


def td3_loop(cfg, task, updates, blocks: bool):
    """`updates` td3.update calls in a lax.scan: blocks of policy_delay calls with a static actor phase, or (not
    blocks) one call per step with the lax.cond phase."""
    per_step = cfg.policy_delay if blocks else 1

    def run(state, batch, key):
        def body(s, k):
            for i, k_update in enumerate(jax.random.split(k, per_step)):
                phase = {"update_actor": i == per_step - 1} if blocks else {}
                s = td3.update(s, batch, k_update, cfg, train_capture=task == 1, use_obstacle=task == 2, **phase)[0]
            return s, None
        return jax.lax.scan(body, state, jax.random.split(key, updates // per_step))[0]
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


PIECES = ("td3.update blocks", "td3.update cond", "bare update")


def build_pieces(task: int, batch: int, updates: int) -> dict:
    """{name: (jit(fn), args)} of PIECES: `updates` updates of each kind at minibatch `batch` (random data)."""
    cfg = td3.TD3Config()
    if updates % cfg.policy_delay:
        raise SystemExit(f"--updates {updates}: must be a multiple of policy_delay = {cfg.policy_delay}")
    obs_c_dim = E.OBS_C_SIZE
    obs_o_dim = E.obs_o_size(E.EnvConfig()) if task == 2 else 0
    key = jax.random.PRNGKey(0)
    state = td3.init(key, cfg, obs_c_dim, obs_o_dim, ACTION_DIM, use_obstacle=task == 2)
    init, opt, bare = bare_loop(cfg, task, obs_c_dim, obs_o_dim, updates)
    params = init(key)
    data = random_batch(key, batch, obs_c_dim, obs_o_dim)
    return {"td3.update blocks": (td3_loop(cfg, task, updates, blocks=True), (state, data, key)),
            "td3.update cond": (td3_loop(cfg, task, updates, blocks=False), (state, data, key)),
            "bare update": (bare, ((params, opt.init(params)), data))}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[256, 1024, 4096, 8192])
    p.add_argument("--task", type=int, default=2, choices=(1, 2))
    p.add_argument("--updates", type=int, default=50, help="updates per timed call")
    a = p.parse_args()
    cfg = td3.TD3Config()
    print(f"{device_name()}, task {a.task}, actor {cfg.actor_hidden}, capture {cfg.capture_hidden}, obstacle "
          f"{cfg.obstacle_hidden}, {a.updates} updates per call", flush=True)
    pieces = {n: build_pieces(a.task, n, a.updates) for n in a.batch}
    compiled = compile_all({(n, name): job for n, jobs in pieces.items() for name, job in jobs.items()})
    rows = []
    with device_turn():
        for n, jobs in pieces.items():
            rate, cond, ceiling = (a.updates / time_compiled(compiled[n, name], *jobs[name][1]) for name in PIECES)
            rows.append({"batch": n, "updates_per_s": rate, "cond_updates_per_s": cond, "bare_updates_per_s": ceiling,
                         "ratio": rate / ceiling})
            print(f"batch {n:>6}: td3.update {rate:>9,.0f}/s (with the lax.cond phase {cond:>9,.0f}/s)  "
                  f"bare MLP update {ceiling:>9,.0f}/s  ratio {rate / ceiling:.2f}", flush=True)
    print(json.dumps({"device": device_name(), "task": a.task, "updates": a.updates, "results": rows}))


if __name__ == "__main__":
    main()
