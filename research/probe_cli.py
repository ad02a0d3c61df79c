"""The command line, checkpoint loading, twin-critic minimum and twist cosine shared by the critic probes
(critic_transfer, obstacle_critic_probe, critic_gradient_probe)."""

import argparse
import pathlib

import jax
import jax.numpy as jnp

from mjx_debris import evaluate, networks


def probe_parser(doc: str) -> argparse.ArgumentParser:
    """The critic probes' command line: RUN_DIR [--step N] [--starts 256] [--seed-index 0]."""
    p = argparse.ArgumentParser(description=doc.split("\n")[0])
    p.add_argument("run_dir", type=pathlib.Path)
    p.add_argument("--step", type=int)
    p.add_argument("--starts", type=int, default=256)
    p.add_argument("--seed-index", type=int, default=0)
    return p


def load_agent(args: argparse.Namespace, task: int):
    """(config, step, one seed's agent) of the checkpoint args.step (default: the latest) of args.run_dir, which must
    be of `task`."""
    cfg, found, step, agents = evaluate.load(args.run_dir, args.step)
    if found != task:
        raise SystemExit(f"error: checkpoint {step} is of task {found}; pass --step of a task-{task} checkpoint")
    return cfg, step, jax.tree.map(lambda x: x[args.seed_index], agents)


def linear_cosine(u: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
    """Cosine of the linear (first three) parts of two twists (or of a twist and a 3-vector)."""
    return u[:3] @ v[:3] / jnp.maximum(jnp.linalg.norm(u[:3]) * jnp.linalg.norm(v[:3]), 1e-9)


def min_q(critic: networks.Critic, params, obs: jnp.ndarray, action: jnp.ndarray) -> jnp.ndarray:
    """min(Q_1, Q_2) of a critic pair, the value eqs. (24), (40) and (41) use: shape of the batch."""
    return networks.apply_twin(critic, params, obs, action).min(axis=0)
