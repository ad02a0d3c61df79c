"""Kinematics of the free-floating manipulator (paper Section II.A), jit- and vmap-able.

Twists are ordered [v; w] (linear first) throughout, as in the paper and in jaxlie.
Functions that take `d` expect its position stage to be current (mjx.fwd_position or mjx.forward run
on d.qpos); `jacobian_at` computes that stage itself.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jaxlie
from mujoco import mjx

from mjx_debris.model import Robot


def base_pose(robot: Robot, qpos: jnp.ndarray) -> jaxlie.SE3:
    """g^I_0, the pose of the base frame in the inertial frame, from the free joint's qpos."""
    q = qpos[robot.idx.base_qpos]
    return jaxlie.SE3(jnp.concatenate([q[3:7] / jnp.linalg.norm(q[3:7]), q[0:3]]))


def forward_kinematics(robot: Robot, qpos: jnp.ndarray) -> jnp.ndarray:
    """Eqs. (1)-(2): g^I_i = g^I_0 e^[xi_1]phi_1 ... e^[xi_i]phi_i gbar^0_i for joint frames 1..7 and the ee.

    Returns (8, 4, 4) homogeneous matrices; row 7 is the end-effector site.
    """
    phi = qpos[robot.idx.arm_qpos]
    g = base_pose(robot, qpos)
    frames = []
    for i in range(robot.n_arm):
        g = g @ jaxlie.SE3.exp(robot.screw_axes[i] * phi[i])
        frames.append(g.as_matrix() @ robot.zero_poses[i])
    frames.append(g.as_matrix() @ robot.zero_poses[-1])
    return jnp.stack(frames)


def vee(skew: jnp.ndarray) -> jnp.ndarray:
    """The vector (..., 3) of skew-symmetric matrices (..., 3, 3): vee([w]x) = w."""
    return jnp.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], axis=-1)


def coupled_qpos(robot: Robot, qpos: jnp.ndarray, j_bm: jnp.ndarray, phi: jnp.ndarray) -> jnp.ndarray:
    """qpos with the arm at angles phi and the base moved as the zero-momentum coupling of eqs. (4)-(5),
    V_b = J_bm phidot, moves it from qpos on the way there (first order in phi - phi0)."""
    v = j_bm @ (phi - qpos[robot.idx.arm_qpos])  # linear part in I, angular part in the base frame (MuJoCo)
    base = base_pose(robot, qpos)
    rot = base.rotation() @ jaxlie.SO3.exp(v[3:])
    return qpos.at[robot.idx.arm_qpos].set(phi).at[robot.idx.base_qpos].set(
        jnp.concatenate([base.translation() + v[:3], rot.wxyz]))


def mass_matrix_blocks(robot: Robot, d: mjx.Data) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """Eq. (3): M_b (6, 6), M_bm (6, n), M_m (n, n) in MuJoCo's free-joint coordinates."""
    m = mjx.full_m(robot.mjx, d)
    b, a = robot.idx.base_qvel, robot.idx.arm_qvel
    return m[b, b], m[b, a], m[a, a]


def coupling_jacobian(robot: Robot, d: mjx.Data) -> jnp.ndarray:
    """Eqs. (4)-(5): J_bm = -M_b^-1 M_bm, the base velocity V_b = J_bm phidot at zero momentum (6, n)."""
    m_b, m_bm, _ = mass_matrix_blocks(robot, d)
    return -jnp.linalg.solve(m_b, m_bm)


def site_jacobian(robot: Robot, d: mjx.Data) -> jnp.ndarray:
    """Eq. (6): [J_b J_m] (6, nv), the ee twist [v; w] in I as a function of all generalized velocities."""
    jacp, jacr = mjx.jac(robot.mjx, d, d.site_xpos[robot.idx.ee_site], robot.idx.ee_body)
    return jnp.concatenate([jacp.T, jacr.T], axis=0)


def generalized_jacobian(robot: Robot, d: mjx.Data) -> jnp.ndarray:
    """Eq. (7): J_ee = J_b J_bm + J_m (6, n), ee twist [v_ee; w_ee] in I per joint velocity at zero momentum."""
    j = site_jacobian(robot, d)
    return j[:, robot.idx.base_qvel] @ coupling_jacobian(robot, d) + j[:, robot.idx.arm_qvel]


def position_stage(robot: Robot, d: mjx.Data) -> mjx.Data:
    """The part of mjx.fwd_position that J_ee needs: kinematics, com frames and the composite inertia M."""
    d = mjx.kinematics(robot.mjx, d)
    d = mjx.com_pos(robot.mjx, d)
    return mjx.crb(robot.mjx, d)


def jacobian_at(robot: Robot, d: mjx.Data, phi: jnp.ndarray) -> jnp.ndarray:
    """J_ee (6, n) with the arm at angles `phi` and the rest of d.qpos unchanged."""
    d = d.replace(qpos=d.qpos.at[robot.idx.arm_qpos].set(phi))
    return generalized_jacobian(robot, position_stage(robot, d))


def manipulability_of(j_ee: jnp.ndarray) -> jnp.ndarray:
    """Eq. (12): lambda = sqrt(det(J_ee J_ee^T))."""
    return jnp.sqrt(jnp.maximum(jnp.linalg.det(j_ee @ j_ee.T), 0.0))


def manipulability(robot: Robot, d: mjx.Data) -> jnp.ndarray:
    """Eq. (12) at the current configuration of d (position stage current)."""
    return manipulability_of(generalized_jacobian(robot, d))


def manipulability_and_gradient(robot: Robot, d: mjx.Data) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Eqs. (12)-(14): lambda and its gradient w.r.t. the arm joints phi (n,), by reverse-mode AD.

    lambda does not depend on the base pose (rotating both rows of J_ee by R leaves det(J J^T) unchanged),
    so the gradient w.r.t. phi is the whole story.
    """
    phi = d.qpos[robot.idx.arm_qpos]
    return jax.value_and_grad(lambda p: manipulability_of(jacobian_at(robot, d, p)))(phi)
