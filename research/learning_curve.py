"""Task-1 learning curve on a small config: deterministic evaluation of the policy every 50 epochs.

Usage: python -m research.learning_curve [--k-c1 10] [--epochs 200] [--hidden 64] [--num-envs 16] [--updates 40]
The smoke preset with 1 seed, `--num-envs` envs, (hidden, hidden) networks, batch 256, `--updates` updates per
epoch, a 1000-row buffer per env and 4 warm-up epochs (the config of tests/test_learning.py at the defaults).
Every 50 epochs the deterministic policy runs 32 episodes from fixed starts (`evaluate.rollout`); prints
return_c, mean and final distance and success rate, then one JSON line.
"""

import argparse
import dataclasses
import json
import time

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax

from benchmarks.common import device_name
from mjx_debris import compose
from mjx_debris import config, evaluate, model, training
from mjx_debris.replay import ReplayConfig

KEYS = ("return_c", "mean_distance", "mean_final_distance", "success_rate")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--k-c1", type=float, default=config.SMOKE.env.k_c1)
    p.add_argument("--epochs", type=int, default=200)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--updates", type=int, default=40)
    a = p.parse_args()
    s = config.SMOKE
    cfg = dataclasses.replace(
        s, env=dataclasses.replace(s.env, k_c1=a.k_c1),
        td3=dataclasses.replace(s.td3, actor_hidden=(a.hidden,) * 2, capture_hidden=(a.hidden,) * 2),
        replay=ReplayConfig(capacity_per_env=1000, priority_capacity=4096, episodes_per_interval=4),
        train=dataclasses.replace(s.train, num_envs=a.num_envs, seeds=1, batch_size=256, updates_per_epoch=a.updates,
                                  warmup_epochs=4))
    task = compose.make_task(cfg, model.load(cfg.model), 1)
    carry = training.init_seeds(task, jax.random.PRNGKey(0))
    run = jax.jit(lambda agents: evaluate.rollout(agents, task.env, 32, jax.random.PRNGKey(1)[None],
                                                  cfg.env.episode_steps))

    def evaluation(epoch):
        report = evaluate.summarize(jax.tree.map(lambda x: x[:, 0], jax.device_get(run(carry.agent))),
                                    cfg.env.control_period, 1)
        row = {"epoch": epoch} | {k: report[k] for k in KEYS}
        print(" ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()), flush=True)
        return row

    print(f"{device_name()}, k_c1 {a.k_c1}, {a.num_envs} envs, ({a.hidden}, {a.hidden}) networks, "
          f"{a.updates} updates per epoch", flush=True)
    rows, t0 = [evaluation(0)], time.perf_counter()
    for epoch in range(1, a.epochs + 1):
        carry, _ = task.epoch_fn(carry)
        if epoch % 50 == 0:
            rows.append(evaluation(epoch))
    print(json.dumps({"device": device_name(), "k_c1": a.k_c1, "seconds": time.perf_counter() - t0, "rows": rows}))


if __name__ == "__main__":
    main()
