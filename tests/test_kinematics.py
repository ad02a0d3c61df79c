"""Kinematics against independent oracles: MuJoCo's C API, finite differences of rollouts, conservation laws."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_debris import kinematics as K
from mjx_debris import model


def random_qpos(rng, m, idx, n):
    q = np.zeros((n, m.nq))
    q[:, idx.base_qpos.start:idx.base_qpos.start + 3] = rng.uniform(-2, 2, (n, 3))
    quat = rng.normal(size=(n, 4))
    q[:, idx.base_qpos.start + 3:idx.base_qpos.stop] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    lo, hi = np.asarray(m.jnt_range[1:8, 0]), np.asarray(m.jnt_range[1:8, 1])
    q[:, idx.arm_qpos] = rng.uniform(lo, hi, (n, 7))
    return q


def zero_momentum_state(m, d, idx, rng, speed=0.5):
    """Arm joints moving at random speeds, base velocity from eq. (5) so the total momentum is zero."""
    d.qpos[idx.arm_qpos] = rng.uniform(-1, 1, 7)
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    phid = rng.uniform(-speed, speed, 7)
    d.qvel[idx.arm_qvel] = phid
    d.qvel[idx.base_qvel] = -np.linalg.solve(full[idx.base_qvel, idx.base_qvel], full[idx.base_qvel, idx.arm_qvel] @ phid)
    mujoco.mj_forward(m, d)


def test_poe_matches_mujoco_frames(robot):
    """Eqs. (1)-(2) for 100 random arm configurations and base poses against mj_kinematics."""
    m, idx = robot.mj, robot.idx
    qs = random_qpos(np.random.default_rng(0), m, idx, 100)
    frames = np.asarray(jax.jit(jax.vmap(lambda q: K.forward_kinematics(robot, q)))(jnp.asarray(qs, jnp.float32)))
    d = mujoco.MjData(m)
    pos_err = rot_err = 0.0
    for q, f in zip(qs, frames):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for i, b in enumerate(idx.link_bodies):
            pos_err = max(pos_err, np.abs(f[i, :3, 3] - d.xpos[b]).max())
            rot_err = max(rot_err, np.abs(f[i, :3, :3] - d.xmat[b].reshape(3, 3)).max())
        pos_err = max(pos_err, np.abs(f[7, :3, 3] - d.site_xpos[idx.ee_site]).max())
        rot_err = max(rot_err, np.abs(f[7, :3, :3] - d.site_xmat[idx.ee_site].reshape(3, 3)).max())
    assert pos_err < 1e-5, pos_err
    assert rot_err < 1e-5, rot_err


def so3_log(r):
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return w * (0.5 if angle < 1e-9 else angle / (2 * np.sin(angle)))


@pytest.fixture(scope="module")
def jacobians(robot):
    @jax.jit
    def f(qpos):
        d = K.position_stage(robot, model.make_data(robot).replace(qpos=qpos))
        return K.generalized_jacobian(robot, d), K.coupling_jacobian(robot, d)
    return f


def test_generalized_jacobian_predicts_free_floating_rollout(robot, jacobians):
    """Eq. (7) and eq. (5) against central differences of a zero-momentum MuJoCo rollout (no torques)."""
    m, idx = robot.mj, robot.idx
    d = mujoco.MjData(m)
    zero_momentum_state(m, d, idx, np.random.default_rng(1))
    h = m.opt.timestep
    traj = []
    for _ in range(300):
        traj.append((d.qpos.copy(), d.qvel.copy(), d.site_xpos[idx.ee_site].copy(),
                     d.site_xmat[idx.ee_site].reshape(3, 3).copy(), d.xpos[idx.base_body].copy(),
                     d.xmat[idx.base_body].reshape(3, 3).copy()))
        mujoco.mj_step(m, d)
        mujoco.mj_kinematics(m, d)
    ee_err, base_err = [], []
    for k in range(1, len(traj) - 1, 25):
        (q, qd, _, _, _, rb), prev, nxt = traj[k], traj[k - 1], traj[k + 1]
        j_ee, j_bm = (np.asarray(a) for a in jacobians(jnp.asarray(q, jnp.float32)))
        phid = qd[idx.arm_qvel]
        v_fd = (nxt[2] - prev[2]) / (2 * h)
        w_fd = so3_log(nxt[3] @ prev[3].T) / (2 * h)
        twist_fd = np.concatenate([v_fd, w_fd])
        ee_err.append(np.linalg.norm(j_ee @ phid - twist_fd) / np.linalg.norm(twist_fd))
        vb_fd = np.concatenate([(nxt[4] - prev[4]) / (2 * h), rb.T @ so3_log(nxt[5] @ prev[5].T) / (2 * h)])
        base_err.append(np.linalg.norm(j_bm @ phid - vb_fd) / np.linalg.norm(vb_fd))
    assert max(ee_err) < 1e-3, ee_err
    assert max(base_err) < 1e-3, base_err


def test_momentum_is_conserved(robot):
    """Zero total linear and angular momentum over 5 s of random joint torques (RK4 at the model time step).

    Measured with mj_subtreeVel, independent of the mass matrix; the scale is the arm's own momentum
    |M_bm phidot|, the momentum the arm would carry on a fixed base.
    """
    m, idx = robot.mj, robot.idx
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    zero_momentum_state(m, d, idx, rng)
    full = np.zeros((m.nv, m.nv))
    steps_per_torque = int(0.5 / m.opt.timestep)
    drift, scale = 0.0, 0.0
    for k in range(int(5.0 / m.opt.timestep)):
        mujoco.mj_fullM(m, d, full)
        if k % steps_per_torque == 0:
            accel = rng.uniform(-0.2, 0.2, 7)  # rad/s^2 per joint, torque scaled by the joint's inertia
        d.ctrl[:] = np.diag(full)[idx.arm_qvel] * accel
        mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        p = m.body_subtreemass[idx.base_body] * d.subtree_linvel[idx.base_body]
        ang = d.subtree_angmom[idx.base_body]
        drift = max(drift, np.linalg.norm(np.concatenate([p, ang])))
        mujoco.mj_fullM(m, d, full)
        scale = max(scale, np.linalg.norm(full[idx.base_qvel, idx.arm_qvel] @ d.qvel[idx.arm_qvel]))
    assert scale > 1.0  # the arm really moved
    assert drift / scale < 1e-4, (drift, scale)


def c_api_site_jacobian(m, d, idx):
    """[J_b J_m] (6, nv) of eq. (6) from mj_jacSite at d's current kinematics."""
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, idx.ee_site)
    return np.vstack([jacp, jacr])


def c_api_jacobian(m, d, idx, phi):
    """J_ee from MuJoCo's C API in float64 at d.qpos with the arm at phi: mj_jacSite and mj_fullM with eqs. (5)-(7)."""
    d.qpos[idx.arm_qpos] = phi
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    j = c_api_site_jacobian(m, d, idx)
    j_bm = -np.linalg.solve(full[idx.base_qvel, idx.base_qvel], full[idx.base_qvel, idx.arm_qvel])
    return j[:, idx.base_qvel] @ j_bm + j[:, idx.arm_qvel]


def c_api_manipulability(m, d, idx, phi):
    """lambda of eq. (12) from c_api_jacobian."""
    j_ee = c_api_jacobian(m, d, idx, phi)
    return np.sqrt(np.linalg.det(j_ee @ j_ee.T))


@pytest.mark.parametrize("overrides", [{}, {"base_mass": 40.0, "base_size": 0.6}])
def test_zero_momentum_jacobian_matches_mujoco(overrides):
    """kinematics.zero_momentum_jacobian (from qpos, the inertias summed by hand) against c_api_jacobian for 20
    random arm configurations and base poses, at the default base and a lighter, smaller one. The base's reaction
    (J_ee minus the fixed-base J_m) is far above the tolerance, so a wrong mass matrix would show."""
    r = model.load(model.ModelConfig(**overrides))
    m, idx = r.mj, r.idx
    qs = random_qpos(np.random.default_rng(6), m, idx, 20)
    got = np.asarray(jax.jit(jax.vmap(lambda q: K.zero_momentum_jacobian(r, q)))(jnp.asarray(qs, jnp.float32)))
    d = mujoco.MjData(m)
    reaction = 0.0
    for q, j in zip(qs, got):
        d.qpos[:] = q
        expected = c_api_jacobian(m, d, idx, q[idx.arm_qpos])
        np.testing.assert_allclose(j, expected, atol=1e-5)
        reaction = max(reaction, np.abs(expected - c_api_site_jacobian(m, d, idx)[:, idx.arm_qvel]).max())
    print(f"largest base reaction in J_ee: {reaction:.3g}")
    assert reaction > 1e-2, reaction


def test_manipulability_gradient_matches_finite_differences(robot):
    m, idx = robot.mj, robot.idx
    qs = random_qpos(np.random.default_rng(3), m, idx, 8)
    qs[:, idx.arm_qpos] *= 0.6  # stay away from the joint limits, where lambda is tiny
    grad = jax.jit(jax.vmap(lambda q: K.manipulability_and_gradient(robot, q)))
    lam, g, _ = (np.asarray(a) for a in grad(jnp.asarray(qs, jnp.float32)))
    d = mujoco.MjData(m)
    eps = 1e-6
    for q, lam_i, g_i in zip(qs, lam, g):
        d.qpos[:] = q
        phi = q[idx.arm_qpos]
        fd = np.array([(c_api_manipulability(m, d, idx, phi + eps * e) - c_api_manipulability(m, d, idx, phi - eps * e))
                       / (2 * eps) for e in np.eye(7)])
        assert lam_i == pytest.approx(c_api_manipulability(m, d, idx, phi), rel=1e-4)
        assert np.linalg.norm(g_i - fd) / np.linalg.norm(fd) < 1e-3, (g_i, fd)
