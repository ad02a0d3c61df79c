"""Data-parallel training (issue #9): the envs of every seed are split over all devices with jax.sharding.

One 1-D mesh (axis "envs") spans `jax.devices()`. Every leaf of a `training.Carry` that indexes envs is split
along its num_envs axis; everything else is replicated:

    env                              (seeds, num_envs, ...)                    split on axis 1
    buffer.data, buffer.episode_id   (seeds, capacity_per_env, num_envs, ...)  split on axis 2
    per's per-env rings and counters (seeds, num_envs, ...)                    split on axis 1
    episode_id                       (seeds, num_envs)                         split on axis 1
    agent, priority (B_p, one flat ring), buffer.ptr/size, per.psi/lam, epoch, key: replicated
    leaves with a zero in their shape (MJX's empty fields, task 1's stored s_o):   replicated

Only the layout of the carry at the edges of each jit is fixed (`constrain`); XLA's SPMD partitioner (GSPMD)
partitions everything in between and inserts the communication. In the compiled epoch that is (4 CPU devices,
read from the HLO): a minibatch gathered from B is a local masked gather plus an all-reduce of the minibatch,
after which every device runs the same TD3 update on it (parameters stay replicated without a gradient
all-reduce); one boolean all-reduce per iteration of MJX's vmapped constraint-solver loop (all devices iterate
until every env has converged, as on one device); in each collection step, for `Env.step_batch`'s pools of
fresh episodes, an all-gather of the finished-env mask, an all-reduce of each pool's keys (every device builds the
whole pool and keeps its own rows) and a boolean one per iteration of its loop; the epoch's statistics; and in
task 2, once per epoch, an all-gather of the whole of B for `replay.rank_and_transfer`, which flattens B's (row,
env) axes. On one device every layout is trivial: a train.py run writes the same metrics as with the unsharded jit.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "envs"


def make_mesh(devices=None) -> Mesh:
    """The 1-D mesh whose axis splits the envs, over `devices` (default: all devices of all processes)."""
    return Mesh(np.asarray(jax.devices() if devices is None else devices), (AXIS,))


def problems(num_envs: int, mesh: Mesh) -> list[str]:
    """One line if num_envs cannot be split evenly over the mesh's devices, else nothing."""
    if num_envs % mesh.size:
        return [f"train.num_envs={num_envs}: must be a multiple of the number of devices ({mesh.size}), "
                "which share the envs equally"]
    return []


def _split(tree, axis: int):
    """The spec of every leaf of `tree` split over the mesh along `axis`; an empty leaf (a zero in its shape, e.g.
    task 1's stored s_o) is replicated, the layout jit gives it on output, so that a function compiled for these
    specs accepts its own outputs."""
    return jax.tree.map(lambda x: PartitionSpec(*[None] * axis, AXIS) if 0 not in x.shape else PartitionSpec(), tree)


def carry_specs(carry):
    """The PartitionSpec of every leaf of a `training.Carry` of all seeds (leading seed axis); see the module
    docstring. `carry` may hold arrays or shapes (jax.ShapeDtypeStruct)."""
    whole = jax.tree.map(lambda _: PartitionSpec(), carry)
    per = carry.per
    return whole.replace(
        env=_split(carry.env, 1),
        buffer=whole.buffer.replace(data=_split(carry.buffer.data, 2), episode_id=_split(carry.buffer.episode_id, 2)),
        per=whole.per.replace(**_split({name: getattr(per, name) for name in
                                        ("episode_id", "success", "episode_return", "completed", "unranked")}, 1)),
        episode_id=_split(carry.episode_id, 1),
    )


def carry_shardings(carry, mesh: Mesh):
    """The NamedSharding of every leaf of a `training.Carry` of all seeds on `mesh`."""
    return jax.tree.map(lambda spec: NamedSharding(mesh, spec), carry_specs(carry))


def constrain(carry, mesh: Mesh):
    """`carry` laid out by `carry_shardings`, inside a jit (jax.lax.with_sharding_constraint)."""
    return jax.lax.with_sharding_constraint(carry, carry_shardings(carry, mesh))


def abstract(like, mesh: Mesh):
    """The shapes `like` (e.g. jax.eval_shape of training.init_seeds) with their shardings on `mesh`, so that a
    checkpoint restores straight into the split layout (each device reads only its part)."""
    return jax.tree.map(lambda x, s: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s), like,
                        carry_shardings(like, mesh))


def replicated(like, mesh: Mesh):
    """The shapes `like` with every leaf whole on each device of `mesh` (the agents' layout in a carry)."""
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=NamedSharding(mesh, PartitionSpec())),
                        like)


def epoch(fn, mesh: Mesh):
    """`fn` (carry of all seeds -> (carry, metrics)) with the carry split over `mesh` on entry and exit and the
    metrics replicated, so that every process can read them."""
    def sharded(carry):
        carry, metrics = fn(constrain(carry, mesh))
        return constrain(carry, mesh), jax.lax.with_sharding_constraint(metrics, NamedSharding(mesh, PartitionSpec()))
    return sharded
