"""A real learning signal (issue: smoke training run): a short task-1 run with tiny networks and few envs,
then the trained policy against the untrained one and against uniformly random actions on the same starts.

Deterministic policy returns are measured by `evaluate.rollout` on 32 fixed starts; the random-action
baseline is the warm-up epochs' episodes (uniform actions) of the same run. The same compiled rollout, with
exploration noise, checks what eval.py --noise does.
"""

import mjx_debris  # noqa: F401  (sets the XLA CPU flag before JAX starts)

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_debris import config, evaluate, model, training
from mjx_debris.replay import ReplayConfig

CFG = dataclasses.replace(
    config.SMOKE,
    model=dataclasses.replace(config.SMOKE.model, integrator="euler"),
    td3=dataclasses.replace(config.SMOKE.td3, actor_hidden=(64, 64), capture_hidden=(64, 64)),
    replay=ReplayConfig(capacity_per_env=1000, priority_capacity=4096, episodes_per_interval=4),
    train=dataclasses.replace(config.SMOKE.train, num_envs=16, seeds=1, batch_size=256, steps_per_epoch=10,
                              updates_per_epoch=40, warmup_epochs=4))
EPOCHS = 300
EPISODES = 32
# Measured on 2026-12-13 after 200 epochs (2-core Intel Xeon, jax 0.10.2, the suite's XLA flags): random actions
# -42.6, untrained -42.1, trained -11.4; mean distance 0.231 -> 0.135 m. The assertions ask for a third of that return
# gain and 30 % of the distance cut (42 % measured). Commits since changed task 1 (capture points within reach of the
# shoulder, theta_tar showing the identity frame, solver caps), and on 2026-12-17 (2-core AMD EPYC, jax 0.10.2) 200
# epochs gave -41.7, -44.7, -28.4 and 0.224 -> 0.150 m (a 33 % cut) with the suite's flags and -22.4, 0.164 m (27 %,
# failing) without them: the bar lay within the spread that rounding alone makes. 300 epochs, same machine: -13.1 and
# 0.126 m (44 %) with the flags, +6.9 and 0.105 m (53 %) without.
RETURN_MARGIN = 10.0
DISTANCE_CUT = 0.3
# The 300 epochs run more than they compile, so their program alone is compiled with XLA's optimisation (level 2,
# conftest's `optimized`) instead of the suite's fast-compile flags. 2-core AMD EPYC, 2026-12-18, `python -m pytest
# -q -s tests/test_learning.py`: 285 s against 372 s; -11.7 and 0.224 -> 0.138 m (a 38 % cut) against -13.1 and
# 0.126 m.


@pytest.fixture(scope="module")
def trained(optimized):
    robot = model.load(CFG.model)
    task = training.Task(CFG, robot, 1)
    carry = training.init_seeds(task, jax.random.PRNGKey(0))
    untrained = jax.tree.map(jnp.copy, carry.agent)  # epoch_fn donates the carry
    epoch_fn = task.epoch_fn.lower(carry).compile(compiler_options=optimized)
    history = []
    for _ in range(EPOCHS):
        carry, metrics = epoch_fn(carry)
        history.append(jax.device_get(metrics))
    run = jax.jit(lambda agents, noise: evaluate.rollout(agents, task.env, EPISODES, jax.random.PRNGKey(1)[None],
                                                         CFG.env.episode_steps, noise=noise))
    ret = lambda agents, noise=0.0: evaluate.summarize(  # noqa: E731
        jax.tree.map(lambda x: x[:, 0], jax.device_get(run(agents, jnp.float32(noise)))), CFG.env.control_period, 1)
    return {"untrained": ret(untrained), "trained": ret(carry.agent), "noisy": ret(carry.agent, 0.1),
            "programs": run._cache_size(), "history": history}


def test_task1_return_improves_over_random(trained):
    before, after, history = trained["untrained"], trained["trained"], trained["history"]
    warmup = [h for h in history[:CFG.train.warmup_epochs] if h["episodes"][0] > 0]
    random_return = np.mean([h["return_c"][0] for h in warmup])
    print(f"random actions {random_return:.2f}, untrained {before['return_c']:.2f}, trained {after['return_c']:.2f}; "
          f"mean distance {before['mean_distance']:.3f} -> {after['mean_distance']:.3f} m")
    assert after["return_c"] > max(random_return, before["return_c"]) + RETURN_MARGIN
    assert after["mean_distance"] < (1.0 - DISTANCE_CUT) * before["mean_distance"]


def test_action_at_bound_is_the_uniform_share_in_the_warmup(trained):
    """Warm-up actions are uniform on [-1, 1]: P(|a| >= 0.99) = 0.01, over 4 epochs x 16 envs x 10 steps x 6 entries
    (standard deviation 0.0016); the bound is three of those."""
    warmup = [h["action_at_bound"][0] for h in trained["history"][:CFG.train.warmup_epochs]]
    assert abs(np.mean(warmup) - (1.0 - training.ACTION_BOUND_FLAG)) < 0.005, warmup


def test_exploration_noise_moves_the_same_starts_elsewhere(trained):
    """evaluate.rollout with noise 0.1 (eval.py --noise): the trained policy from the same 32 starts ends at other
    distances than mu(s) alone, through the same compiled rollout."""
    deterministic, noisy = trained["trained"], trained["noisy"]
    assert noisy["episodes"] == deterministic["episodes"] == EPISODES
    assert noisy["mean_final_distance"] != deterministic["mean_final_distance"]
    assert trained["programs"] == 1  # the noise is a traced argument
