"""train.task2_demo_epochs: after the warmup, task 2's first epochs act with the detour planner (plus exploration
noise), and the actor acts after them; with td3.imitate_planner every stored transition holds the planner's action.
The planner stays finite inside the box, where it steers along the gradient of tasks.box_distance (checked against
finite differences)."""

import dataclasses

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np

from mjx_debris import compose, config, env as E, kinematics as K, model, planner, td3, training
from mjx_debris import tasks as T

S = config.SMOKE
CFG = dataclasses.replace(
    S, env=dataclasses.replace(S.env, episode_steps=5),
    td3=dataclasses.replace(S.td3, exploration_noise=0.0, imitation_weight=1.0, imitate_planner=True),
    replay=dataclasses.replace(S.replay, capacity_per_env=20),
    train=dataclasses.replace(S.train, seeds=1, num_envs=4, warmup_epochs=1, task2_demo_epochs=3))


def test_demo_epochs_act_with_the_detour_planner_then_the_actor():
    task = compose.make_task(CFG, model.load(CFG.model), 2)
    task1_agent = training.task1_agent(CFG, jax.random.PRNGKey(1))
    carry = jax.jit(task.init)(jax.random.PRNGKey(2), task1_agent)
    step = jax.jit(task.collect_step)
    detour = jax.jit(jax.vmap(planner.detour(task.env)))
    actor = td3.act(carry.agent, carry.env.obs_c, carry.env.obs_o, jax.random.PRNGKey(0), 0.0, use_obstacle=True)

    planned = np.asarray(detour(carry.env))
    assert np.abs(planned[:, :3]).max() > 0.1  # the planner moves the ee at these starts

    def stored_action(epoch):
        c, _ = step(carry.replace(epoch=jnp.asarray(epoch, jnp.int32)), None)
        row = int(carry.buffer.ptr)  # this step's row: (num_envs, 6)
        np.testing.assert_allclose(c.buffer.data.expert_action[row], np.clip(planned, -1, 1), atol=1e-6)
        return np.asarray(c.buffer.data.action[row])

    warm = stored_action(0)
    assert np.all(np.abs(warm) <= 1) and not np.allclose(warm, np.asarray(actor))  # uniform random
    for epoch in (1, 3):  # the demo epochs: warmup_epochs <= epoch < warmup_epochs + task2_demo_epochs
        np.testing.assert_allclose(stored_action(epoch), planned, atol=1e-6)  # (two programs: rounding)
    np.testing.assert_allclose(stored_action(4), np.asarray(actor), atol=1e-6)


def test_detour_action_is_finite_and_leads_out_when_the_ee_is_inside_the_box():
    """With the ee and arm points inside the box (box_distance's norm has no gradient at 0 there), the planner
    still gives a finite action, and its linear part leads out of the box."""
    env = E.make_env(model.load(CFG.model), CFG.env, CFG.controller, 2)
    state = jax.jit(env.reset)(jax.random.PRNGKey(4))
    ee = K.forward_kinematics(env.robot, state.data.qpos)[-1]
    rot = jaxlie.SO3(state.task.debris_quat).as_matrix()
    inside = ee[:3, 3] - rot @ (0.5 * jnp.asarray(env.cfg.task.box_half_size) * jnp.array([1.0, 0.2, 0.1]))
    state = state.replace(task=state.task.replace(debris_pos=inside))
    assert float(T.box_distance(ee[:3, 3], inside, state.task.debris_quat, env.cfg.task.box_half_size)) < 0
    action = np.asarray(jax.jit(planner.detour(env))(state))
    assert np.all(np.isfinite(action))
    world_velocity = np.asarray(ee[:3, :3]) @ action[:3]
    assert world_velocity @ np.asarray(rot[:, 0]) > 0  # toward the nearest face, the box's +x one


def test_box_distance_gradient_matches_finite_differences_inside_and_outside():
    """The planner steers along grad box_distance: against central differences at points inside the box, beside a
    face and beyond a corner (away from the kinks), and of unit length."""
    half = (0.15, 0.25, 0.1)
    pos, quat = jnp.array([0.3, -0.1, 0.2]), jaxlie.SO3.from_rpy_radians(0.4, -0.3, 1.1).wxyz
    rot = np.asarray(jaxlie.SO3(quat).as_matrix())
    local = np.array([[0.1, 0.05, 0.02], [-0.03, -0.2, 0.01], [0.25, 0.1, -0.05], [0.3, 0.4, 0.2]])
    points = jnp.asarray(np.asarray(pos) + local @ rot.T, jnp.float32)
    f = lambda x: T.box_distance(x, pos, quat, half)  # noqa: E731
    grads = np.asarray(jax.vmap(jax.grad(f))(points))
    eps = 1e-3
    fd = np.array([[(f(p + eps * e) - f(p - eps * e)) / (2 * eps) for e in np.eye(3)] for p in points])
    np.testing.assert_allclose(grads, fd, atol=2e-3)
    np.testing.assert_allclose(np.linalg.norm(grads, axis=1), 1.0, atol=1e-5)
    assert float(f(points[0])) < 0 and float(f(points[1])) < 0 and float(f(points[3])) > 0
