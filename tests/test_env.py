"""Environment of Sections IV-V: observation layout, reward terms (34)-(38), episode bookkeeping, task geometry.

One compiled task-1 reset/step_batch (batch 4) is shared by the module, and one task-2 vmap(step); the pure pieces
are tested on hand cases.
"""

import mjx_debris  # noqa: F401  (sets the XLA CPU flag before JAX starts)

import jax
import jax.numpy as jnp
import jaxlie
import mujoco
import numpy as np
import pytest
from conftest import committed, jit_committed

from mjx_debris import controller as C
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import planner
from mjx_debris import tasks as T

BATCH = 4


@pytest.fixture(scope="module")
def env1(robot):
    env = E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), task=1)
    return env, jax.jit(jax.vmap(env.reset)), jit_committed(env.step_batch)


@pytest.fixture(scope="module")
def started(env1):
    _, reset, _ = env1
    return reset(jax.random.split(jax.random.key(0), BATCH))


def test_config_problems(robot):
    assert E.EnvConfig().problems() == []
    bad = E.EnvConfig(k_o5=-1.0, zeta=0.0, n_l=1, k_c1=-2.0, task=T.TaskConfig(n_o=27)).problems()
    assert "env.k_o5=-1.0: must be > 0" in bad
    assert "env.zeta=0.0: must be > 0" in bad
    assert "env.n_l=1: must be >= 2" in bad
    assert "env.k_c1=-2.0: must be >= 0" in bad
    assert any(m.startswith("env.task.n_o=27") for m in bad) and len(bad) == 5
    with pytest.raises(ValueError, match="env.k_o5=-1.0"):
        E.make_env(robot, E.EnvConfig(k_o5=-1.0), C.ControllerConfig(), task=1)
    with pytest.raises(ValueError, match="multiple of the model timestep 0.005"):
        E.make_env(robot, E.EnvConfig(control_period=0.0123), C.ControllerConfig(), task=1)
    with pytest.raises(ValueError, match="must be 1 or 2"):
        E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), task=3)
    with pytest.raises(ValueError, match=r"env.task.reach_radius=0.5: must exceed the HOME ee's distance from the "
                                         r"shoulder, 0.6\d\d m"):
        E.make_env(robot, E.EnvConfig(task=T.TaskConfig(reach_radius=0.5)), C.ControllerConfig(), task=1)


def test_action_of_another_size_is_one_clear_error(env1, started):
    env, _, _ = env1
    for size in (5, 7):  # (a 7th entry, a commanded self-motion rate, was removed as a dead end)
        with pytest.raises(ValueError, match=rf"6 entries \(the ee twist\), not shape \({size},\)"):
            jax.eval_shape(jax.vmap(env.step), started, jnp.zeros((BATCH, size)))


def test_observation_sizes_and_layout(env1, started):
    env, _, _ = env1
    s = started
    assert s.obs_c.shape == (BATCH, 38)
    assert s.obs_o.shape == (BATCH, 3 + 7 * 3 * 3 + 26 * 3) == (BATCH, env.obs_o_size)
    # s_c layout (30): phi, phidot, P_ee, ..., P_tar; the arm starts at HOME +- 0.2 rad, at rest
    np.testing.assert_array_less(np.abs(np.asarray(s.obs_c[:, :7]) - np.asarray(E.HOME)), 0.2 + 1e-6)
    np.testing.assert_allclose(s.obs_c[:, 7:14], 0.0, atol=1e-6)
    np.testing.assert_allclose(s.obs_c[:, 26:29], s.task.capture_pos)
    # theta_ee is relative to the HOME ee orientation: reference * rpy(theta_ee) is MuJoCo's site frame, and
    # every start (HOME +- 0.2 rad) stays far from the +-pi wrap that world angles sit on at HOME
    m = env.robot.mj
    d = mujoco.MjData(m)
    for i in range(BATCH):
        d.qpos[:] = np.asarray(s.data.qpos[i])
        mujoco.mj_kinematics(m, d)
        rot = env.reference @ jaxlie.SO3.from_rpy_radians(*np.asarray(s.obs_c[i, 20:23]))
        np.testing.assert_allclose(rot.as_matrix(), d.site_xmat[env.robot.idx.ee_site].reshape(3, 3), atol=1e-5)
    assert np.abs(np.asarray(s.obs_c[:, 20:23])).max() < 1.5
    # s_o (31): P_o, then link points whose first is P_1 (joint 1, 0.1575 m above the 1 m base's top face)
    np.testing.assert_allclose(s.obs_o[:, :3], s.task.debris_pos)
    np.testing.assert_allclose(s.obs_o[:, 3:6], np.tile([0.0, 0.0, 0.6575], (BATCH, 1)), atol=1e-5)
    # the capture point and the debris are written into the mocap bodies
    np.testing.assert_allclose(s.data.mocap_pos[:, env.robot.idx.capture_mocap], s.task.capture_pos)
    np.testing.assert_allclose(s.data.mocap_pos[:, env.robot.idx.debris_mocap], s.task.debris_pos)


def test_link_points_eq33():
    p = jnp.asarray(np.arange(8)[:, None] * np.array([1.0, 0.0, 0.0]) + np.array([0.0, 0.0, 1.0]))
    pts = np.asarray(E.link_points(p, 2))  # L_i1 = P_i, L_i2 = midpoint of P_i P_{i+1}
    assert pts.shape == (14, 3)
    np.testing.assert_allclose(pts[:, 0], [0, 0.5, 1, 1.5, 2, 2.5, 3, 3.5, 4, 4.5, 5, 5.5, 6, 6.5])
    np.testing.assert_allclose(pts[:, 2], 1.0)
    mask = E.self_collision_mask(2)
    assert mask[0, 4] and not mask[0, 3] and not mask[1, 2]  # links 1-3 checked, 1-2 adjacent skipped


def test_surface_points_eq32():
    h = (0.15, 0.25, 0.1)
    b = T.surface_offsets(h, 26)
    assert b.shape == (26, 3)
    kinds = np.sum(np.abs(b) > 0, axis=1)  # 3 nonzero: corner, 2: edge midpoint, 1: face centre
    assert [np.sum(kinds == k) for k in (1, 2, 3)] == [6, 12, 8]
    quat = jaxlie.SO3.from_z_radians(np.pi / 2).wxyz  # x -> y, y -> -x
    pts = np.asarray(T.surface_points(jnp.array([1.0, 2.0, 3.0]), quat, jnp.asarray(b)))
    i = int(np.flatnonzero(np.isclose(b, [0.15, 0.0, 0.0]).all(axis=1))[0])
    np.testing.assert_allclose(pts[i], [1.0, 2.15, 3.0], atol=1e-6)
    j = int(np.flatnonzero(np.isclose(b, [0.15, 0.25, 0.1]).all(axis=1))[0])
    np.testing.assert_allclose(pts[j], [0.75, 2.15, 3.1], atol=1e-6)
    assert T.surface_offsets(h, 56).shape == (56, 3)


def test_reward_terms_hand_cases():
    cfg = E.EnvConfig(k_c1=2.0, k_c2=10.0, k_c3=5.0, k_c4=0.02, k_o1=3.0, k_o2=0.02, k_o3=0.01, k_o4=7.0,
                      k_o5=0.05, zeta=0.05)
    link = jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    far_surf = jnp.array([[0.1, 0.0, 0.0], [5.0, 5.0, 5.0]])  # nearest pair 0.1 m apart
    r = E.reward_terms(cfg, jnp.zeros(3), jnp.array([0.0, 0.04, 0.0]), jnp.array(0.01), link, far_surf, True)
    assert float(r["r_c1"]) == pytest.approx(-2.0 * 0.04, rel=1e-6)
    assert float(r["r_c2"]) == 10.0  # 0.04 <= zeta
    assert float(r["r_c3"]) == -5.0  # lambda 0.01 <= k_c4
    assert float(r["r_o1"]) == pytest.approx(-3.0 * np.exp(-(0.1 - 0.02) ** 2 / 0.01), rel=1e-5)
    assert float(r["r_o2"]) == 0.0  # 0.1 > k_o5
    near_surf = jnp.array([[1.03, 0.0, 0.0], [5.0, 5.0, 5.0]])  # 0.03 m from the second link point
    r = E.reward_terms(cfg, jnp.zeros(3), jnp.array([0.3, 0.0, 0.0]), jnp.array(0.5), link, near_surf, True)
    assert float(r["r_c1"]) == pytest.approx(-0.6, rel=1e-6)
    assert float(r["r_c2"]) == 0.0 and float(r["r_c3"]) == 0.0
    assert float(r["r_o1"]) == pytest.approx(-3.0 * np.exp(-(0.03 - 0.02) ** 2 / 0.01), rel=1e-4)
    assert float(r["r_o2"]) == -7.0
    r = E.reward_terms(cfg, jnp.zeros(3), jnp.array([0.3, 0.0, 0.0]), jnp.array(0.5), link, near_surf, False)
    assert float(r["r_o1"]) == 0.0 and float(r["r_o2"]) == 0.0  # task 1: no obstacle


def task1_walk(cfg: T.TaskConfig, centre, shoulder, keys, steps: int = 3000):
    """Positions and velocities of task-1 capture points, one per key, over `steps` agent steps of 0.1 s, flattened
    to (len(keys) * steps, 3)."""

    def walk(key):
        s0 = T.init_task1(key, cfg, centre, shoulder)
        step = lambda s, k: (lambda s: (s, (s.capture_pos, s.capture_vel)))(
            T.advance_task1(k, cfg, s, centre, shoulder, 0.1))
        return jax.lax.scan(step, s0, jax.random.split(key, steps))[1]

    return tuple(np.asarray(x).reshape(-1, 3) for x in jax.jit(jax.vmap(walk))(keys))


def test_task1_random_walk_keeps_speed_and_ball():
    centre, shoulder = jnp.array([0.6, 0.0, 0.9]), jnp.array([0.0, 0.0, 0.86])
    cfg = T.TaskConfig(workspace_radius=0.2)
    pos, vel = task1_walk(cfg, centre, shoulder, jax.random.key(3)[None])
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), 0.02, rtol=1e-5)
    radius = np.linalg.norm(pos - np.asarray(centre), axis=1)
    assert radius.max() <= 0.2 + 0.02 * 0.1 + 1e-6  # one step past the ball at most, then mirrored back
    assert radius.max() > 0.18  # it does explore the ball (300 s at 2 cm/s)
    cos = np.sum(vel[1:] * vel[:-1], axis=1) / 0.02**2
    assert 0.2 < cos.mean() < 0.95  # the direction is redrawn around the old one every step


def test_task1_points_stay_within_reach_of_the_shoulder():
    """A workspace ball reaching past the arm: starts and walks stay in the part within reach_radius of the
    shoulder, and still fill it (they come close to both spheres)."""
    cfg = T.TaskConfig(workspace_radius=0.5)
    centre, shoulder = jnp.array([0.63, 0.0, 0.85]), jnp.array([0.0, 0.0, 0.86])
    starts = jax.vmap(lambda k: T.init_task1(k, cfg, centre, shoulder).capture_pos)(
        jax.random.split(jax.random.key(4), 2000))
    from_shoulder = np.linalg.norm(np.asarray(starts - shoulder), axis=1)
    from_centre = np.linalg.norm(np.asarray(starts - centre), axis=1)
    assert from_shoulder.max() <= 0.85 + 1e-6 and from_centre.max() <= 0.5 + 1e-6
    assert from_shoulder.max() > 0.84 and from_centre.max() > 0.48
    pos, vel = task1_walk(cfg, centre, shoulder, jax.vmap(jax.random.key)(jnp.arange(4)), steps=20000)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), 0.02, rtol=1e-5)
    from_shoulder = np.linalg.norm(pos - np.asarray(shoulder), axis=1)
    assert from_shoulder.max() <= 0.85 + 2 * 0.02 * 0.1 + 1e-6  # mirrored back within a step or two
    assert from_shoulder.max() > 0.84 and np.linalg.norm(pos - np.asarray(centre), axis=1).max() > 0.45


def test_segment_box_intersection_hand_cases():
    q, h = jnp.array([1.0, 0.0, 0.0, 0.0]), (0.5, 0.5, 0.5)
    hit = lambda a, b: bool(T.segment_hits_box(jnp.array(a), jnp.array(b), jnp.zeros(3), q, h))
    assert hit([-2.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    assert not hit([-2.0, 0.6, 0.0], [2.0, 0.6, 0.0])  # passes beside
    assert not hit([-2.0, 0.0, 0.0], [-0.6, 0.0, 0.0])  # stops short
    assert hit([-2.0, -2.0, 0.0], [0.0, 0.0, 0.0])  # diagonal, ends inside
    assert not hit([-2.0, 0.0, 0.0], [0.0, 2.0, 0.0])  # diagonal, misses the corner (x + 2 = y)
    d = T.box_distance(jnp.array([[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [1.5, 1.5, 0.5]]), jnp.zeros(3), q, h)
    np.testing.assert_allclose(d, [-0.5, 1.0, np.sqrt(2.0)], atol=1e-6)


def task2_starts_from_home(robot, cfg: T.TaskConfig):
    """256 task-2 placements for the arm at HOME: the task states, the start ee, whether the box crosses the
    segment start ee -> capture point, the arm's clearance from the box, and the shoulder (joint 2)."""
    frames = K.forward_kinematics(robot, jnp.zeros(robot.mj.nq).at[3].set(1.0).at[robot.idx.arm_qpos].set(
        jnp.asarray(E.HOME)))
    ee, shoulder = frames[-1, :3, 3], frames[1, :3, 3]
    links = E.link_points(frames[:, :3, 3], 3)
    s = jax.jit(jax.vmap(lambda k: T.init_task2(k, cfg, ee, shoulder, links, 0.5, ee)))(
        jax.random.split(jax.random.key(7), 256))
    hits = jax.vmap(lambda p, c, q: T.segment_hits_box(ee, p, c, q, cfg.box_half_size))(
        s.capture_pos, s.debris_pos, s.debris_quat)
    arm = jnp.concatenate([links, ee[None]])
    clear = jax.vmap(lambda c, q: T.box_distance(arm, c, q, cfg.box_half_size).min())(s.debris_pos, s.debris_quat)
    return s, ee, np.asarray(hits), np.asarray(clear), shoulder


def test_task2_box_lies_across_the_start_line(robot):
    """The behind family: over 256 resets from HOME, the box crosses the segment start ee -> capture point in >= 98%
    (measured 100% with 128 candidates; a single draw is valid ~8% of the time), the point sits on the standoff,
    and the arm starts clear of the box."""
    cfg = T.TaskConfig(**T.BEHIND)
    s, ee, hits, clear, _ = task2_starts_from_home(robot, cfg)
    blocked = np.asarray(s.blocked)
    assert blocked.mean() >= 0.98, blocked.mean()
    assert np.all(hits[blocked])
    standoff = jax.vmap(lambda p, c, q: T.box_distance(p, c, q, cfg.box_half_size))(
        s.capture_pos, s.debris_pos, s.debris_quat)
    np.testing.assert_allclose(np.asarray(standoff), cfg.capture_standoff, atol=1e-5)
    assert np.all(clear[blocked] > cfg.clearance)
    dist = np.linalg.norm(np.asarray(s.capture_pos - ee), axis=1)
    assert np.all((dist >= 0.4 - 1e-6) & (dist <= 0.55 + 1e-6))


def test_task2_line_blocked_off_lets_the_box_lie_beside_the_line(robot):
    """With env.task.line_blocked off the first placement that meets the other conditions is kept: at face
    angles of 92-115 degrees most straight lines then miss the box (ad hoc over 128 env resets: 5% cross), while
    the arm still starts clear of it."""
    cfg = T.TaskConfig(**T.BEHIND | {"face_angle": (1.6, 2.0)}, line_blocked=False)
    s, _, hits, clear, _ = task2_starts_from_home(robot, cfg)
    valid = np.asarray(s.blocked)
    assert valid.mean() >= 0.98, valid.mean()
    assert 0.0 < hits[valid].mean() < 0.5, hits[valid].mean()
    assert np.all(clear[valid] > cfg.clearance)


def test_task2_box_beyond_ee_keeps_the_box_out_in_front_of_the_arm(robot):
    """Behind family: with env.task.box_beyond_ee every valid placement of 256 resets from HOME has the box centre farther from
    the shoulder than the start ee, and >= 98% are valid; without it a third or more of them are nearer."""
    def beyond(cfg):
        s, ee, _, _, shoulder = task2_starts_from_home(robot, cfg)
        farther = np.linalg.norm(np.asarray(s.debris_pos - shoulder), axis=1) > float(jnp.linalg.norm(ee - shoulder))
        return np.asarray(s.blocked), farther

    valid, farther = beyond(T.TaskConfig(**T.BEHIND, box_beyond_ee=True))
    assert valid.mean() >= 0.98, valid.mean()
    assert np.all(farther[valid])
    valid, farther = beyond(T.TaskConfig(**T.BEHIND))
    assert (~farther[valid]).mean() > 0.33, (~farther[valid]).mean()


def test_truncation_and_auto_reset_keep_final_obs(env1, started):
    env, _, step = env1
    n = env.cfg.episode_steps
    s = started.replace(episode_length=jnp.array([n - 1, n - 1, 0, 5], jnp.int32))
    out = step(s, jnp.zeros((BATCH, 6)))
    np.testing.assert_array_equal(out.truncated, [True, True, False, False])
    np.testing.assert_array_equal(out.terminated, False)
    np.testing.assert_array_equal(out.episode_length, [0, 0, 1, 6])
    np.testing.assert_array_equal(out.final["length"], [n, n, 1, 6])
    np.testing.assert_array_equal(out.return_c[:2], 0.0)
    np.testing.assert_allclose(out.final["return_c"], out.reward_c)
    # the true last observation survives the reset; the new one starts a fresh episode at rest
    assert np.all(np.abs(np.asarray(out.final_obs_c[:2] - out.obs_c[:2])).max(axis=1) > 1e-3)
    np.testing.assert_array_equal(out.final_obs_c[2:], out.obs_c[2:])
    np.testing.assert_allclose(out.obs_c[:2, 7:14], 0.0, atol=1e-6)
    moved = np.linalg.norm(np.asarray(out.final_obs_c[:, 26:29] - s.task.capture_pos), axis=1)
    np.testing.assert_allclose(moved, 0.02 * 0.1, rtol=1e-3)  # P_tar of the last step: one period at 2 cm/s
    np.testing.assert_allclose(out.data.mocap_pos[:, env.robot.idx.capture_mocap], out.task.capture_pos)
    assert np.all(np.isfinite(np.asarray(out.rewards["r_c1"])))


def test_nan_instance_is_reset_and_isolated(env1, started):
    _, _, step = env1
    clean = step(started, jnp.zeros((BATCH, 6)))
    poisoned = started.replace(data=started.data.replace(qvel=started.data.qvel.at[0].set(jnp.nan)))
    out = step(poisoned, jnp.zeros((BATCH, 6)))
    assert bool(out.metrics["nan"][0]) and int(out.metrics["nan_resets"][0]) == 1
    assert bool(out.terminated[0]) and not bool(out.success[0]) and int(out.episode_length[0]) == 0
    for name in ("r_c1", "r_c2", "r_c3", "r_o1", "r_o2"):
        assert float(out.rewards[name][0]) == 0.0
    np.testing.assert_array_equal(out.final_obs_c[0], started.obs_c[0])  # last finite observation
    leaves = jax.tree.leaves(out)
    assert all(np.all(np.isfinite(np.asarray(x[0]))) for x in leaves if jnp.issubdtype(x.dtype, jnp.floating))
    # the other instances step exactly as without the poisoned one
    for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(clean)):
        if jnp.issubdtype(a.dtype, jnp.number) or a.dtype == bool:
            np.testing.assert_array_equal(np.asarray(a[1:]), np.asarray(b[1:]))
    np.testing.assert_array_equal(out.metrics["nan_resets"][1:], 0)
    np.testing.assert_array_equal(out.episode_length[1:], 1)


def test_step_batch_builds_the_same_fresh_episode_in_one_pool_or_three(env1, started):
    """Env.step_batch resets the finished envs in pools of ceil(BATCH / RESET_POOL_SHARE) = 1, one after another.
    Env 0, reset after a NaN, starts the same episode whether it finished alone (one pool) or with envs 1 and 2
    (three pools); env 3 steps the same in both."""
    env, _, step = env1
    assert -(-BATCH // E.RESET_POOL_SHARE) == 1
    n = env.cfg.episode_steps
    poisoned = started.replace(data=started.data.replace(qvel=started.data.qvel.at[0].set(jnp.nan)))
    alone = step(poisoned, jnp.zeros((BATCH, 6)))
    crowd = step(poisoned.replace(episode_length=jnp.array([0, n - 1, n - 1, 0], jnp.int32)), jnp.zeros((BATCH, 6)))
    np.testing.assert_array_equal(alone.terminated | alone.truncated, [True, False, False, False])
    np.testing.assert_array_equal(crowd.terminated | crowd.truncated, [True, True, True, False])
    np.testing.assert_array_equal(alone.episode_length, [0, 1, 1, 1])
    np.testing.assert_array_equal(crowd.episode_length, [0, 0, 0, 1])
    for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(crowd)):
        if jnp.issubdtype(a.dtype, jnp.number) or a.dtype == bool:
            np.testing.assert_array_equal(np.asarray(a)[[0, 3]], np.asarray(b)[[0, 3]])
    assert float(jnp.abs(crowd.obs_c[1] - alone.obs_c[1]).max()) > 1e-3  # env 1 started anew in the crowd only


def test_straight_line_policy_reaches_the_moving_capture_point(env1, started):
    """Action = ee-body-frame twist toward P_tar (from s_c only), speed min(0.2, 2 dist) m/s: the
    action -> eq. (29) -> controller -> physics chain brings every ee within zeta (0.05 m) within 6 s."""
    env, _, step = env1
    cfg = env.cfg

    @jax.jit
    @jax.vmap
    def policy(obs_c):
        err = obs_c[26:29] - obs_c[14:17]
        dist = jnp.linalg.norm(err)
        v_world = err / dist * jnp.minimum(cfg.max_linear_twist, 2.0 * dist) + obs_c[29:32]
        rot = env.reference @ jaxlie.SO3.from_rpy_radians(obs_c[20], obs_c[21], obs_c[22])
        return jnp.concatenate([(rot.inverse() @ v_world) / cfg.max_linear_twist, jnp.zeros(3)])

    s, dist, bonus = started, [], []
    for _ in range(60):
        s = step(s, policy(s.obs_c))
        dist.append(np.asarray(s.metrics["distance"]))
        bonus.append(np.asarray(s.rewards["r_c2"]))
    dist, bonus = np.array(dist), np.array(bonus)
    assert np.all(dist.min(axis=0) <= cfg.zeta), dist.min(axis=0)
    assert np.all(np.asarray(s.success)) and not np.any(np.asarray(s.terminated))  # task 1: contact does not end
    np.testing.assert_array_equal(bonus, np.where(dist <= cfg.zeta, cfg.k_c2, 0.0))
    assert np.all(dist[-10:] <= cfg.zeta)  # and it keeps tracking the point


def test_episode_end_hand_cases():
    cfg = E.EnvConfig(zeta=0.05, k_o5=0.05, self_collision_distance=0.05)
    yes, no = jnp.array(True), jnp.array(False)
    end = lambda task, finite, dist, obst, self_d, c=cfg: tuple(
        bool(x) for x in E.episode_end(c, task, finite, jnp.array(dist), jnp.array(obst), jnp.array(self_d)))
    assert end(1, yes, 0.01, 0.01, 0.2) == (False, True, False)  # task 1: contact neither ends nor collides
    assert end(2, yes, 0.01, 0.2, 0.2) == (True, True, False)  # task 2: capture ends it, a success
    assert end(2, yes, 0.3, 0.04, 0.2) == (True, False, False)  # task 2: collision ends it, a failure
    assert end(2, yes, 0.01, 0.04, 0.2) == (True, False, False)  # capture while colliding: a failure
    assert end(2, no, 0.01, 0.2, 0.2) == (True, False, False)  # non-finite physics
    assert end(1, yes, 0.3, 0.2, 0.01) == (False, False, True)  # self-collision is only a metric by default
    strict = E.EnvConfig(terminate_on_self_collision=True)
    assert end(1, yes, 0.3, 0.2, 0.01, strict) == (True, False, True)


@pytest.fixture(scope="module")
def env2(robot):
    env = E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), task=2)
    return env, jit_committed(jax.vmap(env.step))


def box_by_the_elbow(started, offset):
    """Task states with the axis-aligned box's centre `offset` from the elbow P_4, static capture point."""
    elbow = started.obs_o[:, 3 + 3 * 3 * 3:3 + 3 * 3 * 3 + 3]  # L_41 = P_4
    return started.task.replace(debris_pos=elbow + jnp.asarray(offset),
                                debris_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (BATCH, 1)),
                                capture_vel=jnp.zeros((BATCH, 3)))


def test_task2_collision_terminates_and_resets_into_a_blocked_start(robot, started, env2):
    """A box whose +x face centre sits on the elbow P_4: eq. (38) fires, the episode ends as a failure,
    and the auto-reset draws task-2 starts (Section V.B) that are blocked and collision-free."""
    env, step = env2
    cfg = env.cfg
    out = step(started.replace(task=box_by_the_elbow(started, [-cfg.task.box_half_size[0], 0.0, 0.0])),
               jnp.zeros((BATCH, 6)))
    assert np.all(np.asarray(out.terminated)) and not np.any(np.asarray(out.truncated))
    assert not np.any(np.asarray(out.final["success"]))
    np.testing.assert_array_equal(out.rewards["r_o2"], -cfg.k_o4)
    gap = np.asarray(out.metrics["obstacle_distance"])
    assert np.all(gap < 0.01), gap  # the arm holds still under a zero twist
    np.testing.assert_allclose(out.rewards["r_o1"], -cfg.k_o1 * np.exp(-(gap - cfg.k_o2) ** 2 / cfg.k_o3), rtol=1e-5)
    np.testing.assert_allclose(out.reward_o, out.rewards["r_o1"] + out.rewards["r_o2"])
    np.testing.assert_array_equal(out.final["length"], 1)
    np.testing.assert_array_equal(out.episode_length, 0)
    # the fresh starts: box across the start line, s_o consistent with the mocap bodies, no start collision
    assert np.all(np.asarray(out.task.blocked))
    np.testing.assert_allclose(out.obs_o[:, :3], out.task.debris_pos)
    surf = jax.vmap(lambda p, q: T.surface_points(p, q, env.offsets))(out.task.debris_pos, out.task.debris_quat)
    np.testing.assert_allclose(out.obs_o[:, 3 + 63:].reshape(BATCH, 26, 3), surf, atol=1e-6)
    np.testing.assert_allclose(out.data.mocap_pos[:, robot.idx.debris_mocap], out.task.debris_pos)
    np.testing.assert_allclose(out.data.mocap_quat[:, robot.idx.capture_mocap], out.task.capture_quat)
    np.testing.assert_allclose(out.obs_c[:, 29:32], 0.0)  # static capture point
    links = np.asarray(out.obs_o[:, 3:3 + 63]).reshape(BATCH, 21, 3)
    start_gap = np.linalg.norm(links[:, :, None] - np.asarray(surf)[:, None], axis=-1).min(axis=(1, 2))
    assert np.all(start_gap > cfg.k_o5)


def test_detour_turn_aims_the_tool_at_the_box_and_holds_the_ee(robot, started, env2):
    """planner.detour's angular part alone, three agent steps with the box's -y face 0.1 m beside the ee: the tool
    axis turns toward the box's nearest point (measured: 80-96 degrees -> 70-87), and the ee stays where it was."""
    env, step = env2
    beside = jnp.array([0.0, env.cfg.task.box_half_size[1] + 0.1, 0.0])
    state = committed(started.replace(task=started.task.replace(
        debris_pos=started.obs_c[:, 14:17] + beside,  # s_c[14:17] is P_ee
        debris_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (BATCH, 1)), capture_vel=jnp.zeros((BATCH, 3)))))

    def aim_angle_and_ee(s):
        ee = jax.vmap(lambda q: K.forward_kinematics(robot, q)[-1])(s.data.qpos)
        inward = -jax.vmap(jax.grad(T.box_distance), (0, 0, 0, None))(
            ee[:, :3, 3], state.task.debris_pos, state.task.debris_quat, env.cfg.task.box_half_size)
        cos = np.clip(np.sum(np.asarray(ee[:, :3, 2] * inward), axis=1), -1.0, 1.0)
        return np.degrees(np.arccos(cos)), np.asarray(ee[:, :3, 3])

    act = jax.jit(jax.vmap(planner.detour(env)))
    s = state
    for _ in range(3):
        s = step(s, act(s).at[:, :3].set(0.0))
        assert not np.any(np.asarray(s.terminated))
    (angle_start, ee_start), (angle_end, ee_end) = aim_angle_and_ee(state), aim_angle_and_ee(s)
    assert np.all(angle_start - angle_end > 5.0), (angle_start, angle_end)
    assert np.abs(ee_end - ee_start).max() < 5e-3


def test_hidden_capture_orientation_shows_the_identity_frame(robot, env1, started):
    """By default (EnvConfig.observe_capture_orientation=False) s_c is the observation of the identity capture frame,
    task 1's, whatever the frame's orientation; with True, only theta_tar (s_c[32:35]) follows the frame."""
    env, _, _ = env1
    shown_env = E.make_env(robot, E.EnvConfig(observe_capture_orientation=True), C.ControllerConfig(), task=2)
    one = jax.tree.map(lambda x: x[0], started)
    np.testing.assert_array_equal(one.task.capture_quat, [1.0, 0.0, 0.0, 0.0])
    turned = one.task.replace(capture_quat=jaxlie.SO3.from_rpy_radians(0.3, -0.5, 1.1).wxyz)
    identity_obs = np.asarray(shown_env.observe(one.data, one.task)[0])
    np.testing.assert_allclose(np.asarray(env.observe(one.data, turned)[0]), identity_obs, atol=1e-6)
    shown = np.asarray(shown_env.observe(one.data, turned)[0])
    changed = np.flatnonzero(np.abs(shown - identity_obs) > 1e-3)
    assert set(changed) <= {32, 33, 34} and len(changed) > 0, changed


def test_physics_precision_reaches_every_matmul(env1, started):
    """EnvConfig.physics_precision ('highest' by default) is on every dot of the lowered step, so a GPU's TF32
    default cannot reach the physics and controller algebra (on CPU it changes nothing)."""
    _, _, step = env1
    text = step.lower(started, jnp.zeros((BATCH, 6))).as_text()
    dots = [line for line in text.splitlines() if "dot_general" in line]
    assert dots and all("HIGHEST" in line for line in dots), [d for d in dots if "HIGHEST" not in d][:3]


def test_shield_keeps_the_links_off_a_box_the_ee_is_driven_into(robot, started, env2):
    """planner.shield, what env.shield puts before every task-2 step: the box's near face 0.15 m beside the ee
    (across the arm's reach) and a full linear twist straight at it for 20 agent steps. Unshielded, every episode
    ends in a collision (eq. (38)); shielded, none does, and no link point of eq. (33) comes within k_o5 of the box's
    surface (exact distance; measured: 0.100 m at least, the barrier's `safe`; unshielded -0.095 to 0.035 m)."""
    env, step = env2
    half = env.cfg.task.box_half_size
    shield = jax.jit(jax.vmap(planner.shield(env)))
    ee = started.obs_c[:, 14:17]
    ahead = jnp.cross(ee - env.shoulder, jnp.array([0.0, 0.0, 1.0]))
    ahead = ahead / jnp.linalg.norm(ahead, axis=1, keepdims=True)

    def box_facing(e):  # the box's x axis along e, so its -x face looks back at the ee
        side = jnp.cross(e, jnp.array([0.0, 0.0, 1.0]))
        side = side / jnp.linalg.norm(side)
        return jaxlie.SO3.from_matrix(jnp.stack([e, side, jnp.cross(e, side)], axis=1)).wxyz

    state = committed(started.replace(task=started.task.replace(  # as the steps' outputs are: one compile each
        debris_pos=ee + (0.15 + half[0]) * ahead, debris_quat=jax.vmap(box_facing)(ahead),
        capture_pos=ee - 0.5 * ahead, capture_vel=jnp.zeros((BATCH, 3)))))
    toward_box = jax.jit(jax.vmap(lambda s, e: jnp.concatenate(
        [K.forward_kinematics(robot, s.data.qpos)[-1, :3, :3].T @ e, jnp.zeros(3)])))
    box_clearance = jax.jit(lambda obs_o: jax.vmap(T.box_distance, (0, 0, 0, None))(
        obs_o[:, 3:3 + 63].reshape(BATCH, 21, 3), state.task.debris_pos, state.task.debris_quat, half).min(axis=1))

    def drive(filter_action):
        s, collided, clearance = state, np.zeros(BATCH, bool), np.asarray(box_clearance(state.obs_o))
        for _ in range(20):
            s = step(s, filter_action(s, toward_box(s, ahead)))
            collided |= np.asarray(s.terminated) & ~np.asarray(s.final["success"])
            clearance = np.minimum(clearance, np.asarray(box_clearance(s.final_obs_o)))
        return collided, clearance

    assert np.all(np.asarray(box_clearance(state.obs_o)) > 0.12)  # the barrier's safe is 0.1 m
    collided, _ = drive(lambda s, a: a)
    assert np.all(collided)
    collided, clearance = drive(shield)
    assert not np.any(collided) and np.all(clearance > env.cfg.k_o5), clearance


def test_env_shield_is_wired_in_task_2_only(robot):
    """EnvConfig.shield builds the action filter it is given (planner.shield) into task 2's step; task 1 has no box
    to filter for; without a filter, env.shield is a clear error rather than a silent no-op."""
    cfg = E.EnvConfig(shield=True)
    assert E.make_env(robot, cfg, C.ControllerConfig(), task=2, action_filter=planner.shield).shield is not None
    assert E.make_env(robot, cfg, C.ControllerConfig(), task=1, action_filter=planner.shield).shield is None
    assert E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), task=2, action_filter=planner.shield).shield is None
    with pytest.raises(ValueError, match="env.shield=True: the env needs the action filter"):
        E.make_env(robot, cfg, C.ControllerConfig(), task=2)
