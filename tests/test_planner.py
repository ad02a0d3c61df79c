"""The detour planner's barrier on the box (planner.barrier_filter, planner.clearance_rates): its quadratic program
against SciPy's SLSQP, the link-point Jacobians it steers with against MuJoCo's own point Jacobians of the
free-floating system, the clearances' rates now against their finite difference along C MuJoCo's motion, and the
straight line's manipulability spin against the rise of lambda that mjx's Jacobians give."""

import mjx_debris  # noqa: F401  (sets the XLA CPU flag before JAX starts)

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import scipy.optimize
from mujoco import mjx

from mjx_debris import controller as C
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import planner
from mjx_debris import tasks


def test_barrier_filter_solves_the_quadratic_program():
    """argmin |x - u|^2 s.t. rows x >= bounds for 21 random half-spaces in R^6 (as many as link points), a third of
    them violated by u: Hildreth's method against SLSQP, and u itself returned where it is feasible."""
    rng = np.random.default_rng(0)
    for trial in range(5):
        rows = rng.normal(size=(21, 6))
        u = rng.normal(size=6)
        bounds = rows @ u + rng.uniform(-1.0, 0.3, size=21)  # positive slack: violated by u
        ours = np.asarray(jax.jit(planner.barrier_filter)(jnp.asarray(u), jnp.asarray(rows), jnp.asarray(bounds)))
        oracle = scipy.optimize.minimize(lambda x: np.sum((x - u) ** 2), u, jac=lambda x: 2 * (x - u),
                                         constraints={"type": "ineq", "fun": lambda x: rows @ x - bounds,
                                                      "jac": lambda x: rows}, method="SLSQP",
                                         options={"ftol": 1e-12, "maxiter": 500})
        assert oracle.success, oracle.message
        assert np.min(rows @ ours - bounds) > -1e-4, trial  # measured: -2.5e-7 at most
        np.testing.assert_allclose(ours, oracle.x, atol=1e-4, err_msg=str(trial))  # measured: 7e-7 at most
    feasible = rows @ u - 0.5
    np.testing.assert_allclose(np.asarray(planner.barrier_filter(jnp.asarray(u), jnp.asarray(rows),
                                                                 jnp.asarray(feasible))), u, atol=1e-6)


def test_arm_jacobians_match_mujoco_point_jacobians_with_the_base_coupling(robot):
    """planner.arm_jacobians (autodiff of the product of exponentials with the base moved by J_bm) against
    mjx.jac at the same points on their bodies, coupled as eq. (7) couples the ee: J_b J_bm + J_m."""
    env = E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), task=2)
    state = jax.jit(env.reset)(jax.random.PRNGKey(3))
    d = state.data
    jac, point_jacs = jax.jit(lambda d: planner.arm_jacobians(env, d))(d)
    np.testing.assert_allclose(jac, K.generalized_jacobian(robot, d), atol=1e-5)

    j_bm = K.coupling_jacobian(robot, d)
    points = E.link_points(K.forward_kinematics(robot, d.qpos)[:, :3, 3], env.cfg.n_l)
    joint_bodies = robot.mjx.jnt_bodyid[np.asarray(robot.mjx.dof_jntid)[robot.idx.arm_qvel]]
    for k, point in enumerate(points):
        jacp, _ = mjx.jac(robot.mjx, d, point, int(joint_bodies[k // env.cfg.n_l]))  # link i rides on joint i's body
        full = jacp.T
        coupled = full[:, robot.idx.base_qvel] @ j_bm + full[:, robot.idx.arm_qvel]
        np.testing.assert_allclose(point_jacs[k], coupled, atol=1e-5, err_msg=f"link point {k}")


def test_clearance_rates_now_follow_the_motion_mujoco_integrates(robot):
    """planner.clearance_rates' rates now (each link point's coupled Jacobian times the arm's joint velocities, what
    the barrier's momentum term brakes) against the central difference of the box clearances along C MuJoCo's own
    motion: the free-floating arm driven from rest at HOME for 0.5 s by joint torques (its momentum stays zero, so
    the base moves as the coupling of eqs. (4)-(5) says), its qpos moved by -+h qvel with mj_integratePos."""
    m, idx = robot.mj, robot.idx
    env = E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), task=2)
    d = mujoco.MjData(m)
    d.qpos[idx.arm_qpos] = E.HOME
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    accel = np.random.default_rng(4).uniform(-3.0, 3.0, 7)  # rad/s^2 per joint, torque scaled by its inertia
    for _ in range(int(0.5 / m.opt.timestep)):
        mujoco.mj_fullM(m, d, full)
        d.ctrl[:] = np.diag(full)[idx.arm_qvel] * accel
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    ee = K.forward_kinematics(robot, jnp.asarray(d.qpos, jnp.float32))[-1, :3, 3]
    quat = jnp.array([0.9, 0.1, 0.3, 0.2]) / np.sqrt(0.95)
    box = (ee + jnp.array([0.3, 0.1, -0.15]), quat, env.cfg.task.box_half_size)

    def clearances(qpos):
        points = E.link_points(K.forward_kinematics(robot, jnp.asarray(qpos, jnp.float32))[:, :3, 3], env.cfg.n_l)
        return jax.vmap(jax.value_and_grad(tasks.box_distance), (0, None, None, None))(points, *box)

    _, outward = clearances(d.qpos)
    _, now = jax.jit(lambda data: planner.clearance_rates(env, data, outward))(mjx.put_data(m, d))
    h, moved = 1e-3, []
    for sign in (1.0, -1.0):
        qpos = d.qpos.copy()
        mujoco.mj_integratePos(m, qpos, d.qvel, sign * h)
        moved.append(np.asarray(clearances(qpos)[0]))
    difference = (moved[0] - moved[1]) / (2 * h)
    assert np.abs(difference).max() > 0.05, difference  # m/s: the points really move relative to the box
    np.testing.assert_allclose(np.asarray(now), difference, atol=1e-3)  # measured: 4.6e-4 at most, of 0.21 m/s


def test_manipulability_spin_is_the_steepest_rise_mujoco_measures(robot):
    """planner.manipulability_spin near the arm's stretch: moving the joints as J_ee^+ [0; s] asks, lambda (from
    mjx's own site Jacobian and the base coupling, K.manipulability) rises faster along the spin s it returns than
    along 24 random unit spins, by central differences; at HOME, far from lambda_lim, it returns no spin."""
    m, idx = robot.mj, robot.idx
    env = E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), task=2)
    spin_of = jax.jit(lambda qpos: planner.manipulability_spin(env, qpos, 1.0))
    home = mujoco.MjData(m)
    home.qpos[idx.arm_qpos] = E.HOME
    mujoco.mj_forward(m, home)
    np.testing.assert_array_equal(np.asarray(spin_of(jnp.asarray(home.qpos, jnp.float32))), 0.0)

    d = mujoco.MjData(m)
    d.qpos[idx.arm_qpos] = (0.3, 1.0, -0.2, -0.8, 0.4, 0.6, 0.1)  # elbow opened: lambda 0.027
    mujoco.mj_forward(m, d)
    data = mjx.put_data(m, d)
    lam = float(K.manipulability(robot, data))
    lim = env.ctrl_cfg.lambda_lim
    assert lim < lam < 2 * lim, lam  # inside the ramp
    spin = np.asarray(spin_of(data.qpos))
    np.testing.assert_allclose(np.linalg.norm(spin), (2 * lim - lam) / lim, rtol=1e-4)
    joint_rates = np.linalg.pinv(np.asarray(K.generalized_jacobian(robot, data)))

    def rise(s, h=1e-3):
        def lam_at(sign):
            moved = mujoco.MjData(m)
            moved.qpos[:] = d.qpos
            moved.qpos[idx.arm_qpos] += sign * h * joint_rates @ np.concatenate([np.zeros(3), s])
            mujoco.mj_forward(m, moved)
            return float(K.manipulability(robot, mjx.put_data(m, moved)))
        return (lam_at(1.0) - lam_at(-1.0)) / (2 * h)

    ours = rise(spin / np.linalg.norm(spin))
    others = [rise(s / np.linalg.norm(s)) for s in np.random.default_rng(5).normal(size=(24, 3))]
    assert ours > 0 and ours >= max(others) - 1e-5, (ours, max(others))  # measured: 0.0133 against 0.0126 /s
