"""Environment throughput against the raw physics ceiling, in one run on one device.

Usage: python -m benchmarks.env_throughput --batch 256 [--task 1|2] [--steps 10] [--per-instance]
Measures agent steps/s of jit(env.step_batch) (with --per-instance: jit(vmap(env.step)), which builds a fresh
episode for every env at every step) in a lax.scan (random actions) from fresh starts whose episode lengths are
spread out (`benchmarks.common.spread_episodes`: batch / episode_steps envs finish at each step), the physics steps/s
that implies (agent steps x substeps), and raw mjx.step + jac of the same model and batch (benchmarks/mjx_ceiling.py).
All batches compile first, in parallel (`benchmarks.common.compile_all`); then each is timed alone.
Prints a table row per batch as it is measured and, last, one JSON line per batch with keys device, batch, task,
integrator, step, agent_steps_per_s, physics_steps_per_s, raw_mjx_steps_per_s, ratio.
"""

import argparse
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax

from benchmarks.common import compile_all, device_name, device_turn, spread_episodes, time_compiled
from benchmarks.mjx_ceiling import batch_data, raw_rollout
from mjx_debris import controller as C
from mjx_debris import env as E
from mjx_debris import model


def env_rollout(env, steps, per_instance: bool = False):
    step = jax.vmap(env.step) if per_instance else env.step_batch

    def body(state, key):
        action = jax.random.uniform(key, (state.obs_c.shape[0], 6), minval=-1.0, maxval=1.0)
        return step(state, action), None

    return jax.jit(lambda state, key: jax.lax.scan(body, state, jax.random.split(key, steps))[0])


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[256])
    p.add_argument("--task", type=int, default=1, choices=(1, 2))
    p.add_argument("--steps", type=int, default=10, help="agent steps per timed call")
    p.add_argument("--integrator", default=model.ModelConfig.integrator, choices=sorted(model.INTEGRATORS))
    p.add_argument("--per-instance", action="store_true", help="time jit(vmap(env.step)) instead of env.step_batch")
    a = p.parse_args()
    robot = model.load(model.ModelConfig(integrator=a.integrator))
    env = E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), a.task)
    rollout = env_rollout(env, a.steps, a.per_instance)
    raw = raw_rollout(robot, a.steps * env.substeps)
    step_name = "vmap(env.step)" if a.per_instance else "env.step_batch"
    print(f"{'batch':>7} {'agent steps/s':>14} {'physics steps/s':>16} {'raw mjx steps/s':>16} {'ratio':>6}"
          f"   ({device_name()}, task {a.task}, {a.integrator}, {step_name})", flush=True)
    reset = jax.jit(jax.vmap(env.reset))
    keys = {b: jax.random.split(jax.random.PRNGKey(0), b) for b in a.batch}
    starts = {b: jax.eval_shape(reset, keys[b]) for b in a.batch}
    compiled = compile_all({**{("env", b): (rollout, (starts[b], jax.random.PRNGKey(1))) for b in a.batch},
                            **{("reset", b): (reset, (keys[b],)) for b in a.batch},
                            **{("raw", b): (raw, (jax.eval_shape(lambda: batch_data(robot, b)),)) for b in a.batch}})
    results = []
    with device_turn():
        for b in a.batch:
            state = spread_episodes(compiled["reset", b](keys[b]), env.cfg.episode_steps)
            t_env = time_compiled(compiled["env", b], state, jax.random.PRNGKey(1))
            del state
            t_raw = time_compiled(compiled["raw", b], batch_data(robot, b))
            agent = b * a.steps / t_env
            physics, ceiling = agent * env.substeps, b * a.steps * env.substeps / t_raw
            r = {"device": device_name(), "batch": b, "task": a.task, "integrator": a.integrator, "step": step_name,
                 "agent_steps_per_s": agent, "physics_steps_per_s": physics, "raw_mjx_steps_per_s": ceiling,
                 "ratio": physics / ceiling}
            results.append(r)
            print(f"{b:>7} {agent:>14,.0f} {physics:>16,.0f} {ceiling:>16,.0f} {physics / ceiling:>6.2f}", flush=True)
    for r in results:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
