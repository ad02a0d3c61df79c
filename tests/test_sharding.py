"""Data-parallel training (issue #9) on 4 fake CPU devices: a task-1 run whose envs are split over 4 devices, its
epoch compiled ahead of time as train.py compiles it, gives the parameters, buffers and metrics of the same run on
1 device, and its actor takes the same actions; each
device holds a quarter of the envs and of the replay buffer; num_envs that does not split evenly is one line from
run.validate.

XLA reads the device count once, when JAX starts, so the computation runs in a subprocess (this file run as a
script) with XLA_FLAGS=--xla_force_host_platform_device_count=4; both meshes (devices[:1] and all 4) are
compiled there, so JAX starts once. The subprocess inherits the fast-compile XLA_FLAGS of tests/conftest.py.
"""

import dataclasses
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
DEVICES = 4


def tiny_config():
    """SMOKE shrunk to compile fast: euler, 1 seed, 2 envs per device, 5-step episodes, one-layer nets of 16, two
    warm-up epochs (random actions, TD3 updates)."""
    from mjx_debris import config

    s = config.SMOKE
    return dataclasses.replace(
        s, model=dataclasses.replace(s.model, integrator="euler"), env=dataclasses.replace(s.env, episode_steps=5),
        td3=dataclasses.replace(s.td3, actor_hidden=(16,), capture_hidden=(16,), obstacle_hidden=(16,)),
        replay=dataclasses.replace(s.replay, capacity_per_env=20),
        train=dataclasses.replace(s.train, seeds=1, num_envs=2 * DEVICES, steps_per_epoch=5, updates_per_epoch=2,
                                  batch_size=16, warmup_epochs=2))


def test_four_devices_train_like_one():
    """`main` in a fresh JAX with 4 CPU devices, importing this checkout's mjx_debris."""
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
               XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={DEVICES}")
    r = subprocess.run([sys.executable, __file__], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert r.stdout.strip().endswith("ok"), r.stdout[-2000:]


def shard_shapes(x):
    """(device id, shape) of each part of the array x, by device."""
    return sorted((s.device.id, s.data.shape) for s in x.addressable_shards)


def check_split(carry, devices: int):
    """Each device holds num_envs / devices of every env-indexed leaf and a full copy of the rest."""
    num_envs = carry.episode_id.shape[1]
    for name, x, axis in (("env.obs_c", carry.env.obs_c, 1), ("buffer.obs_c", carry.buffer.data.obs_c, 2),
                          ("buffer.episode_id", carry.buffer.episode_id, 2), ("per.completed", carry.per.completed, 1),
                          ("episode_id", carry.episode_id, 1)):
        part = x.shape[:axis] + (num_envs // devices,) + x.shape[axis + 1:]
        assert shard_shapes(x) == [(d, part) for d in range(devices)], (name, shard_shapes(x))
    for name, x in (("actor kernel", carry.agent.actor_params["params"]["out"]["kernel"]),
                    ("priority.obs_c", carry.priority.data.obs_c), ("key", carry.key)):
        assert shard_shapes(x) == [(d, x.shape) for d in range(devices)], (name, shard_shapes(x))


def assert_close(one, four, what: str):
    """Every leaf of the 4-device tree within float32 rounding of the 1-device one."""
    import jax
    import numpy as np

    jax.tree.map(lambda a, b: np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6,
                                                         err_msg=what), one, four)


def main():
    """The warm-up epochs on a mesh of 1 device and on one of 4 from the same initial carry, compared; then one
    epoch with the trained actor from one carry on both meshes, compared at its first step.

    Only the first step of the acting epoch is compared: from there the untrained actor closes a loop through the
    arm that grows the float32 rounding of its forward pass, which the two meshes compile for other batch shapes
    (2 envs against 8), some 2e4-fold in five steps. On a 2-core AMD EPYC the stored transitions' largest
    deviation, as a fraction of assert_close's tolerance, was 0.11, 0.12, 0.87, 2.0 and 2,800 at steps 1-5 (and 1e-3
    after the warm-up epochs, whose random actions leave no such loop)."""
    import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
    import jax

    from mjx_debris import model, run, sharding, training

    assert jax.device_count() == DEVICES, jax.devices()
    cfg = tiny_config()
    assert not cfg.problems(), cfg.problems()
    meshes = {n: sharding.make_mesh(jax.devices()[:n]) for n in (1, DEVICES)}
    assert sharding.problems(6, meshes[DEVICES]) == [
        "train.num_envs=6: must be a multiple of the number of devices (4), which share the envs equally"]
    try:
        run.validate(dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, num_envs=6)))
        raise AssertionError("run.validate accepted num_envs=6 on 4 devices")
    except run.RunError as e:
        assert "train.num_envs=6: must be a multiple of the number of devices (4)" in str(e), e

    robot = model.load(cfg.model)
    tasks = {n: training.Task(cfg, robot, 1, mesh) for n, mesh in meshes.items()}
    # compiled ahead of time for abstract_seeds' shapes and shardings, as train.py does (run.CompileAhead): such a
    # program refuses arguments laid out otherwise, and here it takes init_seeds' carry, its own outputs and
    # device_put copies
    epoch_fns = {n: task.epoch_fn.lower(training.abstract_seeds(task)).compile() for n, task in tasks.items()}
    carry = training.init_seeds(tasks[DEVICES], jax.random.PRNGKey(0))
    check_split(carry, DEVICES)
    # Through the host: a copy that shares no buffer with `carry` (each epoch donates its carry).
    carries = {1: jax.device_put(jax.device_get(carry), sharding.carry_shardings(carry, meshes[1])), DEVICES: carry}
    metrics = {}
    for n, epoch_fn in epoch_fns.items():
        for _ in range(cfg.train.warmup_epochs):
            carries[n], metrics[n] = epoch_fn(carries[n])
    check_split(carries[DEVICES], DEVICES)
    for part in ("agent", "buffer", "env"):
        assert_close(getattr(carries[1], part), getattr(carries[DEVICES], part), part)
    assert_close(metrics[1], metrics[DEVICES], "metrics")

    shared = jax.device_get(carries[1])
    first_slot = int(shared.buffer.ptr[0])
    first_step = {}
    for n, epoch_fn in epoch_fns.items():
        acted, _ = epoch_fn(jax.device_put(shared, sharding.carry_shardings(shared, meshes[n])))
        first_step[n] = jax.tree.map(lambda x: x[:, first_slot], acted.buffer.data)
        assert int(acted.agent.step[0]) == (cfg.train.warmup_epochs + 1) * cfg.train.updates_per_epoch
    assert_close(first_step[1], first_step[DEVICES], "first transition of the acting epoch")
    print("ok")


if __name__ == "__main__":
    main()
