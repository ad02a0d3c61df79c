"""The SE(3) controller in closed loop with MJX physics (RK4, 5 ms), batch 32 under jit(vmap).

The rollouts carry the nullspace obstacle term (controller.obstacle_gain, not in the paper) toward a box given per
call: placed far away (FAR_BOX), every link clearance exceeds obstacle_influence, the term is exactly zero and the
controller is the paper's; one compiled rollout then serves both (compiles dominate on 2 cores).
"""

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
import pytest
from conftest import jit_committed
from mujoco import mjx

from mjx_debris import controller as C
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import model

HOME = np.array([0.0, 0.7, 0.0, -1.4, 0.0, 0.9, 0.0])  # elbow bent, a dexterous configuration
BATCH, SUBSTEPS, PERIODS = 32, 20, 40  # 40 control periods of 0.1 s = 4 s per rollout call
ENV_CFG = E.EnvConfig()  # the task-2 box size and the link points (n_L) of the obstacle term
OBSTACLE_GAIN = 300.0
FAR_BOX = (jnp.full((BATCH, 3), 100.0, jnp.float32), jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (BATCH, 1)))


def make_rollout(robot, cfg, compiler_options=None):
    """Rollout of PERIODS control periods toward a target moving at constant world velocity, the internal motion
    commanded at `internal_rate` (rad/s; zero: the paper's controller), the obstacle term toward the box at
    box_pos, box_quat (FAR_BOX: none)."""

    def run(d, state, target_pos, target_quat, target_vel, t0, internal_rate, box_pos, box_quat):
        rot = jaxlie.SO3(target_quat)
        twist = jnp.concatenate([rot.inverse() @ target_vel, jnp.zeros(3)])  # target's body twist
        clearances = E.box_clearances(ENV_CFG, box_pos, box_quat)

        def period(carry, k):
            d, state = carry
            t = t0 + (k + 1) * SUBSTEPS * robot.mjx.opt.timestep
            g_t = jaxlie.SE3.from_rotation_and_translation(rot, target_pos + target_vel * t)
            d, state, info = C.control_period(robot, cfg, state, d, g_t, twist, SUBSTEPS, clearances, internal_rate)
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
    return start, make_rollout(robot, C.ControllerConfig(obstacle_gain=OBSTACLE_GAIN), optimized)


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
    _, _, info = rollout(d, state, jnp.asarray(pos), jnp.asarray(quat), jnp.zeros((BATCH, 3)), jnp.zeros(BATCH),
                         jnp.zeros(BATCH), *FAR_BOX)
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
                         jnp.zeros(BATCH), jnp.zeros(BATCH), *FAR_BOX)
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
        d, state, info = rollout(d, state, pos, g0.rotation().wxyz, v, jnp.zeros(BATCH), jnp.zeros(BATCH), *FAR_BOX)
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
    args = (d, state, far, g0.rotation().wxyz, jnp.zeros((BATCH, 3)), jnp.zeros(BATCH), jnp.zeros(BATCH), *FAR_BOX)
    _, _, info_on = rollout(*args)
    field_off = C.ControllerConfig(singularity_avoidance=False, obstacle_gain=OBSTACLE_GAIN)
    _, _, info_off = make_rollout(robot, field_off)(*args)
    lam_on = np.asarray(info_on["manipulability"])
    lam_off = np.nan_to_num(np.asarray(info_off["manipulability"]), nan=0.0)  # NaN: the arm collapsed
    assert np.all(np.isfinite(lam_on)) and np.all(np.isfinite(np.asarray(info_on["pose_error"])))
    assert lam_on.min() > 0.005, lam_on.min()  # floor documented in docs/controller.md
    assert np.median(lam_off.min(axis=1)) < 0.5 * np.median(lam_on.min(axis=1))
    assert np.asarray(info_on["field_active"]).any()


def test_commanded_internal_rate_moves_the_joints_and_holds_the_ee(robot, setup):
    """controller.control's internal_rate (not in the paper): at 0.2 rad/s for 4 s toward the start pose, the joints
    (MJX's qpos) travel along the self-motion while the ee (MJX's kinematics) stays at its pose; at rate 0 they
    stay. Measured: median joint travel 0.78 rad against 0.02 rad, the ee within 2e-6 m and 4e-6 rad (batch 32)."""
    start, rollout = setup
    phi0 = jnp.asarray(HOME + np.random.default_rng(4).uniform(-0.3, 0.3, (BATCH, 7)), jnp.float32)
    d, state, g0, _ = start(phi0)
    g0 = jaxlie.SE3(g0)
    travel, worst = {}, {}
    for rate in (0.0, 0.2):
        end, _, info = rollout(d, state, g0.translation(), g0.rotation().wxyz, jnp.zeros((BATCH, 3)),
                               jnp.zeros(BATCH), jnp.full(BATCH, rate, jnp.float32), *FAR_BOX)
        travel[rate] = np.linalg.norm(np.asarray(end.qpos[:, robot.idx.arm_qpos] - phi0), axis=1)
        worst[rate] = (float(np.max(info["position_error"])), float(np.max(info["orientation_error"])))
    print(f"median joint travel {np.median(travel[0.0]):.3f} -> {np.median(travel[0.2]):.3f} rad; largest ee position "
          f"and orientation errors by rate {worst}")
    assert np.all(travel[0.2] > 0.5) and np.all(travel[0.0] < 0.1), (travel[0.0], travel[0.2])
    for position, orientation in worst.values():
        assert position < 1e-4 and orientation < 1e-4, worst
    assert rollout.compiles() == 1  # the rates are float32 as the other tests' zeros (a weak-typed 0.2 recompiles)


def test_obstacle_term_moves_the_links_off_a_box(robot, setup):
    """controller.obstacle_gain (not in the paper; env.step hands it the debris box in task 2): a fixed target, the
    box's -y face 0.1 m beside the elbow P_4 (link point L_41). After the 4 s the links' U_o toward that box is below
    a quarter of what the same rollout leaves with the box far away (the paper's controller); the ee holds within
    5 mm over the first control period (an agent step) in both, and over all 4 s under the paper's controller.
    Measured: U_o 0.19-1.04 at the start, 0.14-1.12 after 4 s without the term and 0 with it; the largest ee error
    4.2 mm in the first period with the term, then up to 54 mm in periods 3-8 as the arm swings off the box (7 mm at
    4 s), 1.5e-6 m without."""
    start, rollout = setup
    rng = np.random.default_rng(5)
    d, state, g0, _ = start(jnp.asarray(HOME + rng.uniform(-0.3, 0.3, (BATCH, 7)), jnp.float32))
    g0 = jaxlie.SE3(g0)
    joints = jax.jit(lambda qpos: jax.vmap(K.forward_kinematics, (None, 0))(robot, qpos))
    elbow = jax.vmap(E.link_points, (0, None))(joints(d.qpos)[:, :, :3, 3], ENV_CFG.n_l)[:, 3 * ENV_CFG.n_l]
    box = (elbow + jnp.asarray([0.0, ENV_CFG.task.box_half_size[1] + 0.1, 0.0]), FAR_BOX[1])
    influence = C.ControllerConfig().obstacle_influence

    @jax.jit
    def potential(qpos):
        clear = jax.vmap(lambda f, p, q: E.box_clearances(ENV_CFG, p, q)(f))(joints(qpos), *box)
        return jax.vmap(C.obstacle_potential, (0, None))(clear, influence)

    u, worst = {}, {}
    for name, toward in (("paper", FAR_BOX), ("obstacle term", box)):
        end, _, info = rollout(d, state, g0.translation(), g0.rotation().wxyz, jnp.zeros((BATCH, 3)), jnp.zeros(BATCH),
                               jnp.zeros(BATCH), *toward)
        u[name] = np.asarray(potential(end.qpos))
        error = np.asarray(info["position_error"])
        worst[name] = (float(error[:, :SUBSTEPS].max()), float(error.max()))  # first period, all 4 s
    u_start = np.asarray(potential(d.qpos))
    print(f"U_o at the start {u_start.min():.3f}-{u_start.max():.3f}, after 4 s {u['paper'].min():.3f}-"
          f"{u['paper'].max():.3f} (paper), {u['obstacle term'].max():.3f} at most (obstacle term); largest ee "
          f"position errors (first period, all 4 s) {worst}")
    assert np.all(u_start > 0.1), u_start  # the links feel the box
    assert np.all(u["obstacle term"] < 0.25 * u["paper"]), (u, u_start)
    assert worst["paper"][1] < 5e-3 and worst["obstacle term"][0] < 5e-3, worst
    assert rollout.compiles() == 1  # the box is float32 like FAR_BOX (a weak-typed box would compile again)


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
    assert C.ControllerConfig(obstacle_gain=-1.0, obstacle_influence=0.0).problems() == [
        "controller.obstacle_gain=-1.0: must be >= 0", "controller.obstacle_influence=0.0: must be > 0"]
