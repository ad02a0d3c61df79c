"""Where the time of one agent step (`env.step`) goes: its pieces timed alone at one batch, in one run on one device.

Usage: python -m benchmarks.step_anatomy [--batch 64] [--task 1|2] [--integrator rk4|euler]
Pieces, each jit(vmap(...)) over the batch (env.step_batch: jit), compiled together (`benchmarks.common.compile_all`),
then timed alone (best of 3 after a warm-up):
  raw physics      the ceiling: `substeps` raw mjx.step + ee Jacobian (benchmarks/mjx_ceiling.py)
  control period   controller.control_period: the manipulability gradient, then `substeps` controlled steps
  gradient         kinematics.manipulability_and_gradient alone (inside control period, once per agent step)
  reset branch     the fresh episode that `env.step` builds for every env and keeps only where one ended
  observation      env.observe
  env.step         the whole agent step (random actions), jit(vmap(env.step))
  env.step_batch   the same with the fresh episodes built only for the envs that finished (Env.step_batch)
Both whole steps start from fresh starts whose episode lengths are spread out (`benchmarks.common.spread_episodes`:
batch / episode_steps envs finish at each step).
Also the size of each piece's jaxpr (equations, nested ones included): what tracing and XLA compile work through.
Prints a line per piece and, last, one JSON line.
"""

import argparse
import json

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import jaxlie

from benchmarks.common import compile_all, device_name, device_turn, spread_episodes, time_compiled
from benchmarks.mjx_ceiling import batch_data, raw_rollout
from mjx_debris import controller as C
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import model


def equations(jaxpr) -> int:
    """Equations of a jaxpr, counting those of the jaxprs nested in its primitives (scan bodies, calls, every
    branch of a cond)."""
    total = 0
    for eqn in jaxpr.eqns:
        total += 1
        for param in eqn.params.values():
            for inner in param if isinstance(param, tuple) else (param,):
                inner = getattr(inner, "jaxpr", None)
                if inner is not None:
                    total += equations(getattr(inner, "jaxpr", inner))
    return total


def build_pieces(robot, env, batch: int) -> dict:
    """{name: (jit(fn), args)} for the pieces of the module docstring, on `batch` envs."""
    def precise(fn):
        """`fn` under EnvConfig.physics_precision, as env.step and env.reset apply it."""
        def wrapped(*args):
            with jax.default_matmul_precision(env.cfg.physics_precision):
                return fn(*args)
        return wrapped

    @precise
    def control_period(state):
        g_ee = jaxlie.SE3.from_matrix(K.forward_kinematics(robot, state.data.qpos)[-1])
        return C.control_period(robot, env.ctrl_cfg, state.ctrl, state.data, g_ee, jnp.zeros(6), env.substeps)

    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    state = jax.jit(jax.vmap(env.reset))(keys)
    spread = spread_episodes(state, env.cfg.episode_steps)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (batch, 6), minval=-1.0, maxval=1.0)
    raw_data = batch_data(robot, batch)
    return {
        "raw physics": (raw_rollout(robot, env.substeps), (raw_data,)),
        "control period": (jax.jit(jax.vmap(control_period)), (state,)),
        "gradient": (jax.jit(jax.vmap(precise(lambda s: K.manipulability_and_gradient(robot, s.data.qpos)[:2]))),
                     (state,)),
        "reset branch": (jax.jit(jax.vmap(precise(env._start))), (keys,)),
        "observation": (jax.jit(jax.vmap(precise(lambda s: env.observe(s.data, s.task)))), (state,)),
        "env.step": (jax.jit(jax.vmap(env.step)), (spread, actions)),
        "env.step_batch": (jax.jit(env.step_batch), (spread, actions)),
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--task", type=int, default=1, choices=(1, 2))
    p.add_argument("--integrator", default=model.ModelConfig.integrator, choices=sorted(model.INTEGRATORS))
    a = p.parse_args()
    robot = model.load(model.ModelConfig(integrator=a.integrator))
    env = E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), a.task)
    pieces = build_pieces(robot, env, a.batch)
    sizes = {name: equations(jax.make_jaxpr(fn)(*args).jaxpr) for name, (fn, args) in pieces.items()}
    compiled = compile_all(pieces)
    print(f"{'piece':>15} {'ms per agent step':>18} {'of env.step':>12} {'jaxpr eqns':>11}"
          f"   ({device_name()}, batch {a.batch}, task {a.task}, {a.integrator}, {env.substeps} substeps)", flush=True)
    with device_turn():
        seconds = {name: time_compiled(compiled[name], *args) for name, (_, args) in pieces.items()}
    for name in pieces:
        print(f"{name:>15} {1e3 * seconds[name]:>18.2f} {seconds[name] / seconds['env.step']:>12.2f} "
              f"{sizes[name]:>11,}", flush=True)
    print(json.dumps({"device": device_name(), "batch": a.batch, "task": a.task, "integrator": a.integrator,
                      "substeps": env.substeps, "ms": {k: 1e3 * v for k, v in seconds.items()},
                      "jaxpr_equations": sizes}))


if __name__ == "__main__":
    main()
