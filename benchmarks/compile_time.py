"""How long the training epochs take to trace, lower and compile, one task after the other or both at once.

Usage: python -m benchmarks.compile_time [--preset paper] [--parallel] [--tasks 1 2] [--init] [--epochs 0]
       [--num-envs N] [--updates-per-epoch G]
Traces and lowers each task's epoch function for the default carry shapes (no data is built: the carry is
abstract), then compiles it; with --parallel the compiles run in one thread per task, as `run.train` does.
With --init, also each task's init (`task.init_fn`: the envs' first episodes, the buffers, task 2's critics),
which `run.train` compiles on the main thread when the task starts: task 2's lies between the two tasks.
With --epochs N, then runs N epochs of each compiled task (after one warm-up epoch) and reports the median,
so that compile flags can be judged by what they cost at run time too.
Prints a line per step and, last, one JSON line. XLA_FLAGS set in the environment apply (e.g. autotuning).
"""

import argparse
import dataclasses
import json
import os
import threading
import time

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import numpy as np

from benchmarks.common import device_name
from mjx_debris import config as config_lib
from mjx_debris import model, training


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="paper", choices=sorted(config_lib.PRESETS))
    p.add_argument("--tasks", type=int, nargs="+", default=[1, 2], choices=(1, 2))
    p.add_argument("--parallel", action="store_true")
    p.add_argument("--init", action="store_true", help="also trace, lower and compile each task's init")
    p.add_argument("--epochs", type=int, default=0)
    p.add_argument("--num-envs", type=int)
    p.add_argument("--updates-per-epoch", type=int)
    a = p.parse_args()
    cfg = config_lib.PRESETS[a.preset]
    loop = {k: v for k, v in (("num_envs", a.num_envs), ("updates_per_epoch", a.updates_per_epoch)) if v}
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **loop))
    robot = model.load(cfg.model)
    result = {"device": device_name(), "preset": a.preset, "parallel": a.parallel, "num_envs": cfg.train.num_envs,
              "updates_per_epoch": cfg.train.updates_per_epoch,
              "xla_flags": os.environ.get("XLA_FLAGS", "")}
    lowered, tasks, compiled = {}, {}, {}
    for t in a.tasks:
        task = tasks[t] = training.Task(cfg, robot, t)
        t0 = time.perf_counter()
        lowered[t] = task.epoch_fn.lower(training.abstract_seeds(task))
        result[f"task{t}_lower_s"] = time.perf_counter() - t0
        print(f"task {t}: traced and lowered in {result[f'task{t}_lower_s']:.1f} s", flush=True)

    def compile_one(t):
        t0 = time.perf_counter()
        compiled[t] = lowered[t].compile()
        result[f"task{t}_compile_s"] = time.perf_counter() - t0
        print(f"task {t}: compiled in {result[f'task{t}_compile_s']:.1f} s", flush=True)

    t0 = time.perf_counter()
    if a.parallel:
        threads = [threading.Thread(target=compile_one, args=(t,)) for t in a.tasks]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    else:
        for t in a.tasks:
            compile_one(t)
    result["compile_wall_s"] = time.perf_counter() - t0
    print(f"all compiles: {result['compile_wall_s']:.1f} s wall ({device_name()})", flush=True)
    for t in a.tasks if a.init else ():
        t0 = time.perf_counter()
        init = tasks[t].init_fn.lower(*training.abstract_init_inputs(tasks[t]))
        t1 = time.perf_counter()
        init.compile()
        result[f"task{t}_init_lower_s"], result[f"task{t}_init_compile_s"] = t1 - t0, time.perf_counter() - t1
        print(f"task {t} init: traced and lowered in {t1 - t0:.1f} s, compiled in "
              f"{result[f'task{t}_init_compile_s']:.1f} s", flush=True)
    agents = None
    for t in a.tasks if a.epochs else ():
        if t == 2 and agents is None:
            agents = training.init_seeds(training.Task(cfg, robot, 1), jax.random.PRNGKey(1)).agent
        carry = training.init_seeds(tasks[t], jax.random.PRNGKey(0), agents if t == 2 else None)
        times = []
        for _ in range(a.epochs + 1):
            t0 = time.perf_counter()
            carry, metrics = compiled[t](carry)
            jax.block_until_ready(metrics)
            times.append(time.perf_counter() - t0)
        result[f"task{t}_epoch_s"] = float(np.median(times[1:]))
        print(f"task {t}: median epoch {result[f'task{t}_epoch_s'] * 1e3:.1f} ms over {a.epochs}", flush=True)
        if t == 1:
            agents = carry.agent
    print(json.dumps(result))


if __name__ == "__main__":
    main()
