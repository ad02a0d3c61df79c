"""Environment throughput against the raw physics ceiling, in one run on one device.

Usage: python -m benchmarks.env_throughput --batch 256 [--task 1|2] [--steps 10]
Measures agent steps/s of jit(vmap(env.step)) in a lax.scan (random actions), the physics steps/s that implies
(agent steps x substeps), and raw mjx.step + jac of the same model and batch (benchmarks/mjx_ceiling.py).
All batches compile first, in parallel (`benchmarks.common.compile_all`); then each is timed alone.
Prints a table row per batch as it is measured and, last, one JSON line with keys device, batch, agent_steps_per_s, physics_steps_per_s,
raw_mjx_steps_per_s, ratio.
"""

import argparse
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax

from benchmarks.common import compile_all, device_name, device_turn, time_compiled
from benchmarks.mjx_ceiling import batch_data, raw_rollout
from mjx_debris import controller as C
from mjx_debris import env as E
from mjx_debris import model


def env_rollout(env, steps):
    def body(state, key):
        action = jax.random.uniform(key, (state.obs_c.shape[0], 6), minval=-1.0, maxval=1.0)
        return jax.vmap(env.step)(state, action), None

    return jax.jit(lambda state, key: jax.lax.scan(body, state, jax.random.split(key, steps))[0])


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[256])
    p.add_argument("--task", type=int, default=1, choices=(1, 2))
    p.add_argument("--steps", type=int, default=10, help="agent steps per timed call")
    p.add_argument("--integrator", default=model.ModelConfig.integrator, choices=sorted(model.INTEGRATORS))
    a = p.parse_args()
    robot = model.load(model.ModelConfig(integrator=a.integrator))
    env = E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), a.task)
    rollout = env_rollout(env, a.steps)
    raw = raw_rollout(robot, a.steps * env.substeps)
    print(f"{'batch':>7} {'agent steps/s':>14} {'physics steps/s':>16} {'raw mjx steps/s':>16} {'ratio':>6}"
          f"   ({device_name()}, task {a.task}, {a.integrator})", flush=True)
    reset = jax.jit(jax.vmap(env.reset))
    keys = {b: jax.random.split(jax.random.PRNGKey(0), b) for b in a.batch}
    starts = {b: jax.eval_shape(reset, keys[b]) for b in a.batch}
    compiled = compile_all({**{("env", b): (rollout, (starts[b], jax.random.PRNGKey(1))) for b in a.batch},
                            **{("reset", b): (reset, (keys[b],)) for b in a.batch},
                            **{("raw", b): (raw, (jax.eval_shape(lambda: batch_data(robot, b)),)) for b in a.batch}})
    results = []
    with device_turn():
        for b in a.batch:
            state = compiled["reset", b](keys[b])
            t_env = time_compiled(compiled["env", b], state, jax.random.PRNGKey(1))
            del state
            t_raw = time_compiled(compiled["raw", b], batch_data(robot, b))
            agent = b * a.steps / t_env
            physics, ceiling = agent * env.substeps, b * a.steps * env.substeps / t_raw
            r = {"device": device_name(), "batch": b, "task": a.task, "integrator": a.integrator,
                 "agent_steps_per_s": agent, "physics_steps_per_s": physics, "raw_mjx_steps_per_s": ceiling,
                 "ratio": physics / ceiling}
            results.append(r)
            print(f"{b:>7} {agent:>14,.0f} {physics:>16,.0f} {ceiling:>16,.0f} {physics / ceiling:>6.2f}", flush=True)
    for r in results:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
