"""The detour planner's barrier on the box (planner.barrier_filter, planner.clearance_rates): its quadratic program
against SciPy's SLSQP, and the link-point Jacobians it steers with against MuJoCo's own point Jacobians of the
free-floating system."""

import mjx_debris  # noqa: F401  (sets the XLA CPU flag before JAX starts)

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
from mujoco import mjx

from mjx_debris import controller as C
from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import planner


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
