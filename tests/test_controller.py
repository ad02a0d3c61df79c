"""The SE(3) controller in closed loop with MJX physics (RK4, 5 ms), batch 32 under jit(vmap); one compiled rollout
serves the tests (compiles dominate on 2 cores)."""

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
import pytest
from conftest import jit_committed
from mujoco import mjx

from mjx_debris import controller as C
from mjx_debris import kinematics as K
from mjx_debris import model

HOME = np.array([0.0, 0.7, 0.0, -1.4, 0.0, 0.9, 0.0])  # elbow bent, a dexterous configuration
BATCH, SUBSTEPS, PERIODS = 32, 20, 40  # 40 control periods of 0.1 s = 4 s per rollout call


def make_rollout(robot, cfg, compiler_options=None):
    """Rollout of PERIODS control periods toward a target moving at constant world velocity."""

    def run(d, state, target_pos, target_quat, target_vel, t0):
        rot = jaxlie.SO3(target_quat)
        twist = jnp.concatenate([rot.inverse() @ target_vel, jnp.zeros(3)])  # target's body twist

        def period(carry, k):
            d, state = carry
            t = t0 + (k + 1) * SUBSTEPS * robot.mjx.opt.timestep
            g_t = jaxlie.SE3.from_rotation_and_translation(rot, target_pos + target_vel * t)
            d, state, info = C.control_period(robot, cfg, state, d, g_t, twist, SUBSTEPS)
            return (d, state), info

        (d, state), info = jax.lax.scan(period, (d, state), jnp.arange(PERIODS))
        return d, state, jax.tree.map(lambda x: x.reshape(-1), info)  # (PERIODS * SUBSTEPS,)

    return jit_committed(jax.vmap(run), compiler_options=compiler_options)


@pytest.fixture(scope="module")
def setup(robot, optimized):
    """The starts, and the rollout that the tests call 8 times, compiled with XLA's optimisation (conftest's
    `optimized`): a call then runs in a third of the time (benchmarks/RESULTS.md, "Compile time")."""
    start = jax.jit(jax.vmap(lambda phi: (lambda d: (d, C.init_state(robot, d), C.ee_pose(robot, d).wxyz_xyz,
                                                        K.manipulability(robot, d)))(
        mjx.forward(robot.mjx, model.make_data(robot, phi=phi)))))
    return start, make_rollout(robot, C.ControllerConfig(), optimized)


def reachable_targets(start, rng):
    """Starts near HOME; targets = ee poses of nearby dexterous configurations within 0.3 m / 30 deg."""
    phi0 = HOME + rng.uniform(-0.4, 0.4, (4 * BATCH, 7))
    phi1 = phi0 + rng.uniform(-0.25, 0.25, (4 * BATCH, 7))
    _, _, g0, lam0 = start(jnp.asarray(phi0, jnp.float32))
    _, _, g1, lam1 = start(jnp.asarray(phi1, jnp.float32))
    g0, g1 = jaxlie.SE3(g0), jaxlie.SE3(g1)
    dist = np.asarray(jnp.linalg.norm(g1.translation() - g0.translation(), axis=-1))
    angle = np.asarray(jnp.linalg.norm((g0.rotation().inverse() @ g1.rotation()).log(), axis=-1))
    ok = (dist < 0.3) & (angle < np.pi / 6) & (np.asarray(lam0) > 0.03) & (np.asarray(lam1) > 0.03)
    sel = np.flatnonzero(ok)[:BATCH]
    assert len(sel) == BATCH
    return phi0[sel], np.asarray(g1.translation())[sel], np.asarray(g1.rotation().wxyz)[sel]


def test_converges_from_random_starts(setup):
    start, rollout = setup
    phi0, pos, quat = reachable_targets(start, np.random.default_rng(0))
    d, state, _, _ = start(jnp.asarray(phi0, jnp.float32))
    _, _, info = rollout(d, state, jnp.asarray(pos), jnp.asarray(quat), jnp.zeros((BATCH, 3)), jnp.zeros(BATCH))
    final_e = np.asarray(info["pose_error"][:, -1])
    final_p = np.asarray(info["position_error"][:, -1])
    assert np.all(final_e < 1e-4), final_e  # settle time 4 s (docs/controller.md)
    assert np.all(final_p < 5e-3), final_p


def test_tracks_target_moving_at_2cm_per_s(setup):
    start, rollout = setup
    rng = np.random.default_rng(1)
    phi0 = HOME + rng.uniform(-0.3, 0.3, (BATCH, 7))
    d, state, g0, _ = start(jnp.asarray(phi0, jnp.float32))
    g0 = jaxlie.SE3(g0)
    vel = rng.normal(size=(BATCH, 3))
    vel = 0.02 * vel / np.linalg.norm(vel, axis=1, keepdims=True)
    _, _, info = rollout(d, state, g0.translation(), g0.rotation().wxyz, jnp.asarray(vel, jnp.float32),
                         jnp.zeros(BATCH))
    after_settle = np.asarray(info["position_error"][:, SUBSTEPS * 10:])  # after 1 s
    assert after_settle.max() < 0.01, after_settle.max()


def test_internal_motion_bounded_over_20_s(robot, setup):
    start, rollout = setup
    rng = np.random.default_rng(2)
    d, state, g0, _ = start(jnp.asarray(HOME + rng.uniform(-0.3, 0.3, (BATCH, 7)), jnp.float32))
    g0 = jaxlie.SE3(g0)
    vel = rng.normal(size=(BATCH, 3))
    vel = jnp.asarray(0.02 * vel / np.linalg.norm(vel, axis=1, keepdims=True), jnp.float32)
    peak, pos = 0.0, g0.translation()
    for call in range(5):  # 5 x 4 s, the target going back and forth by 8 cm
        v = vel * (-1) ** call
        d, state, info = rollout(d, state, pos, g0.rotation().wxyz, v, jnp.zeros(BATCH))
        pos = pos + v * PERIODS * SUBSTEPS * robot.mjx.opt.timestep
        peak = max(peak, float(jnp.abs(info["internal_motion"]).max()))
        assert np.all(np.isfinite(np.asarray(info["pose_error"])))
    assert peak < 0.5, peak  # rad/s, bound documented in docs/controller.md
    assert rollout.compiles() == 1  # one program for data made by mjx.forward (call 1) and by mjx.step (calls 2-5)


def test_singularity_field_keeps_manipulability_up(robot, setup):
    """A target 1 m beyond reach: the field holds lambda above a floor; without it lambda falls lower."""
    start, rollout = setup
    rng = np.random.default_rng(3)
    d, state, g0, _ = start(jnp.asarray(HOME + rng.uniform(-0.3, 0.3, (BATCH, 7)), jnp.float32))
    g0 = jaxlie.SE3(g0)
    far = g0.translation() + jnp.asarray([1.0, 0.0, 0.8])
    args = (d, state, far, g0.rotation().wxyz, jnp.zeros((BATCH, 3)), jnp.zeros(BATCH))
    _, _, info_on = rollout(*args)
    field_off = C.ControllerConfig(singularity_avoidance=False)
    _, _, info_off = make_rollout(robot, field_off)(*args)
    lam_on = np.asarray(info_on["manipulability"])
    lam_off = np.nan_to_num(np.asarray(info_off["manipulability"]), nan=0.0)  # NaN: the arm collapsed
    assert np.all(np.isfinite(lam_on)) and np.all(np.isfinite(np.asarray(info_on["pose_error"])))
    assert lam_on.min() > 0.005, lam_on.min()  # floor documented in docs/controller.md
    assert np.median(lam_off.min(axis=1)) < 0.5 * np.median(lam_on.min(axis=1))
    assert np.asarray(info_on["field_active"]).any()


def test_exp_map_target():
    """Eq. (29) with a pure translation and a pure rotation, against closed forms."""
    g = jaxlie.SE3.from_rotation_and_translation(jaxlie.SO3.from_z_radians(0.5), jnp.array([1.0, 2.0, 3.0]))
    moved = C.target_pose(g, jnp.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.5)
    np.testing.assert_allclose(moved.translation(), [1 + 0.1 * np.cos(0.5), 2 + 0.1 * np.sin(0.5), 3], atol=1e-6)
    turned = C.target_pose(g, jnp.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0]), 0.25)
    np.testing.assert_allclose(turned.rotation().as_matrix(), jaxlie.SO3.from_z_radians(0.75).as_matrix(), atol=1e-6)


def test_pose_error_gradient_is_the_time_derivative():
    """Eq. (9): dE_g/dt = grad E_g . V for a body twist V (finite differences of eq. 8)."""
    g_t = jaxlie.SE3.exp(jnp.array([0.1, -0.2, 0.3, 0.2, 0.1, -0.3]))
    g = jaxlie.SE3.exp(jnp.array([0.3, 0.1, -0.1, -0.4, 0.2, 0.5]))
    v = jnp.array([0.5, -0.3, 0.2, 0.4, -0.6, 0.1])
    h = 1e-3
    e_plus, _ = C.pose_error(g_t, g @ jaxlie.SE3.exp(v * h))
    e_minus, _ = C.pose_error(g_t, g @ jaxlie.SE3.exp(-v * h))
    _, grad = C.pose_error(g_t, g)
    assert float(grad @ v) == pytest.approx(float(e_plus - e_minus) / (2 * h), rel=1e-3)


def test_gains_violating_stability_are_rejected():
    bad = C.ControllerConfig(kp=(100.0,) * 6, kd=(1.0,) * 6, ki=(200.0,) * 6)
    msgs = bad.problems()
    assert len(msgs) == 6 and all("kd*(kp + ki*kd) > ki*kp" in m for m in msgs)
    assert C.ControllerConfig().problems() == []
    assert "controller.kp" in C.ControllerConfig(kp=(1.0, -1.0, 1.0, 1.0, 1.0, 1.0)).problems()[0]
