"""Robustness of a training run (issue #8), in-process on one tiny config: too many non-finite gradient updates
stop run.train with a readable checkpoint; a NaN in one env's physics is reset and reaches neither the replay
buffers nor the agent; a full disk stops run.train with one line and leaves the previous checkpoint intact.

Compiles dominate on a CPU, so the module compiles task 1's init and epoch once (`tiny`): run.train's loop runs
for real, but `shared_task` hands it the module's compiled training.Task and init instead of compiling its own
(every run here stops in task 1). JAX's persistent cache would not do: the same init, traced after the epoch,
lowers to differently numbered HLO and misses it.
"""

import dataclasses
import errno
import os
import pathlib
import types

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

from mjx_debris import checkpoint, compose, config, model, run, sharding, training

S = config.SMOKE
TINY = dataclasses.replace(  # the same run as TINY in tests/test_run.py: 4 + 2 epochs
    S, model=dataclasses.replace(S.model, integrator="euler"), env=dataclasses.replace(S.env, episode_steps=5),
    replay=dataclasses.replace(S.replay, capacity_per_env=20),
    train=dataclasses.replace(S.train, seeds=1, num_envs=4, task1_episodes=16, task2_episodes=8, checkpoint_every=1,
                              steps_per_epoch=5, updates_per_epoch=2, batch_size=16, warmup_epochs=1,
                              final_eval_episodes=0))  # these runs stop in task 1
ENOSPC = os.strerror(errno.ENOSPC)  # "No space left on device"
# What orbax raised when its array write filled a 300 kB tmpfs (tensorstore's error, paths shortened).
TENSORSTORE_FULL = ValueError('RESOURCE_EXHAUSTED: Error writing "0/0.0" in OCDBT database at local file "ocdbt/": '
                              'Failed writing: "ocdbt/d/c160": Failed to write 510323 bytes to file 4: No space left '
                              "on device [os_error_code='28']")


@pytest.fixture(scope="module")
def tiny():
    """TINY's task-1 Task with init and epoch compiled once, a training.init_seeds over that init, and the shapes of
    the carry, for restoring checkpoints."""
    task = training.Task(TINY, model.load(TINY.model), 1)
    keys = jax.random.split(jax.random.PRNGKey(0), TINY.train.seeds)
    init = jax.jit(lambda k: sharding.constrain(jax.vmap(task.init)(k), task.mesh)).lower(keys).compile()

    def init_seeds(given, key, agents=None):
        """training.init_seeds for task 1, with the compiled init (the same program)."""
        assert given is task and agents is None, "these runs must stop in task 1"
        return init(jax.random.split(key, TINY.train.seeds))

    carry = init(keys)
    like = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), carry)
    task.epoch_fn = task.epoch_fn.lower(carry).compile()
    return types.SimpleNamespace(task=task, init_seeds=init_seeds, like=like)


@pytest.fixture
def shared_task(tiny, monkeypatch):
    """run.train gets the module's compiled task-1 Task, epoch and init instead of building and compiling its own."""
    def task(cfg, robot, task_id, mesh=None):
        assert cfg == TINY
        return tiny.task if task_id == 1 else None  # task 2 is never reached

    class Precompiled:
        """run.CompileAhead without compiling: the module's compiled task-1 epoch and init."""

        def __init__(self, task, with_init, after=None):
            self.task = task

        def ready(self):
            return True

        def wait(self, interrupt, started):
            return True

        def get(self):
            assert self.task is tiny.task, "these runs must stop in task 1"
            return tiny.task.epoch_fn

        def init_seeds(self, key, agents):
            return training.init_seeds(self.task, key, agents)  # the module's compiled init (patched below)

    monkeypatch.setattr(compose, "make_task", task)
    monkeypatch.setattr(run, "CompileAhead", Precompiled)
    monkeypatch.setattr(training, "init_seeds", tiny.init_seeds)


def all_finite(tree) -> bool:
    return all(np.isfinite(np.asarray(leaf)).all() for leaf in jax.tree.leaves(tree))


def restore_latest(out: pathlib.Path, like):
    """(step, meta, carry) of the latest checkpoint of the run in `out`, read the way eval.py and --resume read it."""
    mngr = checkpoint.manager(out / "checkpoints")
    try:
        step, meta = checkpoint.read_meta(mngr)
        return step, meta, checkpoint.restore(mngr, step, like)
    finally:
        mngr.close()


def test_too_many_nonfinite_updates_stop_the_run_with_a_readable_checkpoint(tiny, shared_task, tmp_path,
                                                                             monkeypatch):
    """The capture critics' target parameters start as NaN (as after a divergence), so every TD target and loss is
    non-finite: after epoch 1, 2 of 2 updates were skipped (> 0.1 * 2) and the run stops with checkpoint 1."""
    def diverged(task, key, agents=None):
        carry = tiny.init_seeds(task, key, agents)
        capture = carry.agent.capture
        nan_target = jax.tree.map(lambda x: jnp.full_like(x, jnp.nan), capture.target)
        return carry.replace(agent=carry.agent.replace(capture=capture.replace(target=nan_target)))

    monkeypatch.setattr(training, "init_seeds", diverged)
    out = tmp_path / "run"
    with pytest.raises(run.RunError, match="max_skipped_fraction") as e:
        run.train(TINY, out)
    assert str(e.value) == ("2 of 2 gradient updates were non-finite (more than train.max_skipped_fraction=0.1); "
                            f"stopped with a checkpoint in {out / 'checkpoints'}")
    step, meta, carry = restore_latest(out, tiny.like)
    assert step == 1 and [h["skipped_updates"] for h in meta["history"]] == [[2.0]]
    assert int(carry.epoch[0]) == 1 and int(carry.agent.skipped_updates[0]) == 2
    assert all(np.isnan(leaf).all() for leaf in jax.tree.leaves(carry.agent.capture.target))
    assert all_finite((carry.agent.actor_params, carry.agent.capture.params, carry.buffer))


def test_nan_physics_in_one_env_is_reset_and_reaches_neither_buffers_nor_agent(tiny):
    """After a warm-up epoch, env 0's joint velocities become NaN; the next epoch resets that env (a terminal,
    zero-reward transition), keeps every buffer and parameter finite, and training goes on."""
    task = tiny.task
    carry, _ = task.epoch_fn(tiny.init_seeds(task, jax.random.PRNGKey(1)))
    data = carry.env.data
    carry = carry.replace(env=carry.env.replace(data=data.replace(qvel=data.qvel.at[0, 0].set(jnp.nan))))
    row = int(carry.buffer.ptr[0])  # where the poisoned step's transitions go
    carry, metrics = task.epoch_fn(carry)
    assert metrics["nan_resets"].tolist() == [1]
    assert carry.env.metrics["nan_resets"][0].tolist() == [1, 0, 0, 0]  # env 0 was reset, the others ran on
    stored = jax.tree.map(lambda x: x[0, row, 0], carry.buffer.data)
    assert float(stored.discount) == 0.0 and float(stored.reward_c) == 0.0
    assert metrics["skipped_updates"].tolist() == [0]
    for part in (carry.buffer, carry.priority, carry.agent, carry.env, metrics):
        assert all_finite(part)
    carry, metrics = task.epoch_fn(carry)
    assert int(carry.epoch[0]) == 3 and metrics["skipped_updates"].tolist() == [0]
    for part in (carry.buffer, carry.priority, carry.agent, carry.env, metrics):
        assert all_finite(part)


def fail_checkpoint_2(error: Exception):
    """A fault: orbax raises `error` when asked to write checkpoint 2."""
    def inject(monkeypatch, out):
        save = ocp.CheckpointManager.save

        def failing(self, step, *args, **kwargs):
            if step == 2:
                raise error
            return save(self, step, *args, **kwargs)

        monkeypatch.setattr(ocp.CheckpointManager, "save", failing)
    return inject


def metrics_to_dev_full(monkeypatch, out):
    """A fault: epoch 2's metrics line goes to /dev/full, where every write fails with ENOSPC."""
    log = run.Logger.log

    def log_to_full_disk(self, h):
        if h["epoch"] == 2:
            (out / "metrics.jsonl").unlink()
            (out / "metrics.jsonl").symlink_to("/dev/full")
        log(self, h)

    monkeypatch.setattr(run.Logger, "log", log_to_full_disk)


@pytest.mark.parametrize("inject, failed", [
    (fail_checkpoint_2(OSError(errno.ENOSPC, ENOSPC)), "checkpoint 2 in {checkpoints}"),
    (fail_checkpoint_2(TENSORSTORE_FULL), "checkpoint 2 in {checkpoints}"),
    pytest.param(metrics_to_dev_full, "the metrics in {out}", marks=pytest.mark.skipif(
        not pathlib.Path("/dev/full").exists(), reason="needs /dev/full")),
], ids=["checkpoint-oserror", "checkpoint-tensorstore", "metrics-dev-full"])
def test_full_disk_stops_with_one_line_and_keeps_the_previous_checkpoint(inject, failed, tiny, shared_task, tmp_path,
                                                                         monkeypatch):
    """Epoch 2's write fails with ENOSPC: run.train raises one line naming the path and the error and saying that
    checkpoint 1 is intact; checkpoint 1 restores."""
    out = tmp_path / "run"
    inject(monkeypatch, out)
    with pytest.raises(run.RunError) as e:
        run.train(TINY, out)
    what = failed.format(checkpoints=(out / "checkpoints").resolve(), out=out)
    assert str(e.value) == (f"could not write {what}: {ENOSPC}; stopped: checkpoint 1 in {out / 'checkpoints'} is "
                            "intact; free space, then continue with --resume")
    step, meta, carry = restore_latest(out, tiny.like)
    assert step == 1 and len(meta["history"]) == 1
    assert int(carry.epoch[0]) == 1 and all_finite((carry.agent, carry.buffer))
