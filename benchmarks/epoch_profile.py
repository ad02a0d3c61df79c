"""Where the time of one training epoch goes, and the peak device memory of a training run.

Usage: python -m benchmarks.epoch_profile [--preset paper] [--task 1|2] [--epochs 3] [tyro-free overrides:
       --num-envs N --seeds S --batch-size B --integrator rk4|euler]
In one run on one device, each piece compiled separately (all at once, in parallel) and timed (best of 3 after a
warm-up):
raw mjx.step + jac for the epoch's physics steps (the ceiling), the env alone (K steps, random actions),
collection (K steps: act + env + buffer insert), learning (G updates incl. sampling), all vmapped over the
seeds, from the freshly initialized carry and again from the carry after one epoch (the state the timed epochs
start from); then `--epochs` epochs of the real donating epoch function, without and with the host fetch of
the metrics, and the allocator's peak bytes. Prints a line per piece and, last, one JSON line.
"""

import argparse
import dataclasses
import json
import time

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax

from benchmarks.common import compile_all, device_name, device_turn, time_compiled
from benchmarks.env_throughput import env_rollout
from benchmarks.mjx_ceiling import batch_data, raw_rollout
from mjx_debris import compose
from mjx_debris import config as config_lib
from mjx_debris import model, training


def fresh_carry(task: training.Task) -> training.Carry:
    """The seeds' carry at the start of `task` (task 2's agents from a fresh task-1 carry): what a profile starts
    from."""
    agents = None
    if task.task == 2:
        agents = training.init_seeds(compose.make_task(task.cfg, task.robot, 1), jax.random.PRNGKey(1)).agent
    return training.init_seeds(task, jax.random.PRNGKey(0), agents)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="paper", choices=sorted(config_lib.PRESETS))
    p.add_argument("--task", type=int, default=1, choices=(1, 2))
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--num-envs", type=int)
    p.add_argument("--seeds", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--integrator")
    a = p.parse_args()
    cfg = config_lib.PRESETS[a.preset]
    loop = {k: v for k, v in (("num_envs", a.num_envs), ("seeds", a.seeds), ("batch_size", a.batch_size)) if v}
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **loop))
    if a.integrator:
        cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, integrator=a.integrator))
    robot = model.load(cfg.model)
    task = compose.make_task(cfg, robot, a.task)
    k_steps, g_updates = cfg.train.steps_per_epoch, cfg.train.updates_per_epoch
    seeds, envs = cfg.train.seeds, cfg.train.num_envs
    carry = fresh_carry(task)
    head = (f"{device_name()}, preset {a.preset}, task {a.task}, {seeds} seeds x {envs} envs, K={k_steps}, "
            f"G={g_updates}, batch {cfg.train.batch_size}, {cfg.model.integrator}")
    print(head, flush=True)
    rows = {}

    def record(name, seconds):
        rows[name] = seconds
        print(f"{name:>28}: {seconds * 1e3:10.1f} ms", flush=True)

    physics_steps = k_steps * task.env.substeps
    flat_env = jax.tree.map(lambda x: x.reshape((seeds * envs,) + x.shape[2:]), carry.env)
    collect = jax.jit(jax.vmap(lambda c: jax.lax.scan(task.collect_step, c, None, length=k_steps)[0]))
    learn = jax.jit(jax.vmap(lambda c: jax.lax.scan(task.learn_step, c, None, length=task.update_blocks)[0]))
    fns = compile_all({
        "raw": (raw_rollout(robot, physics_steps), (jax.eval_shape(lambda: batch_data(robot, seeds * envs)),)),
        "env": (env_rollout(task.env, k_steps), (flat_env, jax.random.PRNGKey(2))),
        "collect": (collect, (carry,)), "learn": (learn, (carry,)), "epoch": (task.epoch_fn, (carry,))})
    print("compiled every piece", flush=True)
    with device_turn():
        record("raw physics (ceiling)", time_compiled(fns["raw"], batch_data(robot, seeds * envs)))
        record("env steps", time_compiled(fns["env"], flat_env, jax.random.PRNGKey(2)))
        del flat_env
        record("collect (act+env+insert)", time_compiled(fns["collect"], carry))
        record("learn (sample+update)", time_compiled(fns["learn"], carry))
        carry, _ = fns["epoch"](carry)  # the donating epoch that run.train uses
        jax.block_until_ready(carry)
        record("collect, after one epoch", time_compiled(fns["collect"], carry))
        record("learn, after one epoch", time_compiled(fns["learn"], carry))
        for name, fetch in (("whole epoch", jax.block_until_ready), ("epoch incl. host fetch", jax.device_get)):
            t0 = time.perf_counter()
            for _ in range(a.epochs):
                carry, metrics = fns["epoch"](carry)
                fetch(metrics)
            jax.block_until_ready(carry)
            record(name, (time.perf_counter() - t0) / a.epochs)
    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    print(f"{'peak device memory':>28}: {peak / 2**30:10.2f} GiB" if peak else "peak device memory: not reported",
          flush=True)
    env_steps = seeds * envs * k_steps
    print(json.dumps({"device": device_name(), "preset": a.preset, "task": a.task, "seeds": seeds, "num_envs": envs,
                      "steps_per_epoch": k_steps, "updates_per_epoch": g_updates, "batch_size": cfg.train.batch_size,
                      "integrator": cfg.model.integrator, "seconds": rows, "peak_bytes": peak,
                      "env_steps_per_s": env_steps / rows["epoch incl. host fetch"],
                      "raw_physics_steps_per_s": seeds * envs * physics_steps / rows["raw physics (ceiling)"]}))


if __name__ == "__main__":
    main()
