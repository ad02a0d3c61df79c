"""Scripted ee-twist policies that know the task: the straight line to the capture point, and a detour round
the debris box (task 2). `research/scripted_baseline.py` measures them; `train.task2_demo_epochs` collects
task-2 demonstrations with the detour.

Both send the ee body twist a proportional law asks for: linear part gain * (goal - P_ee) in the ee frame, in
units of env.max_linear_twist and clipped to [-1, 1]; angular part zero, unless the detour's `turn` > 0 turns the
tool axis (the ee's z) toward the box's point nearest the ee, at `turn` (1/s) times the sine of their angle. That
keeps the wrist on the far side of the ee from the box, and at the capture point it aims the tool into the capture
face.
- straight: goal = P_tar, the box ignored; with `reach_spin` > 0 the angular part is the manipulability spin: as
  lambda of eq. (12) falls from 2 lambda_lim to lambda_lim it ramps up to `reach_spin` rad/s along the spin that
  raises lambda fastest (capture asks for the position only, so the tool may turn to keep the arm off its stretch).
- detour: while the ee is behind the plane of the capture face, the goal is a waypoint `margin` in front of P_tar
  along the face normal, and within `margin` of the box the part of the velocity that points into the box is
  replaced by a push out of it, so the ee slides round; once in front of that plane it goes straight to P_tar.
  The arm point of eq. (33) nearest the box, when within `margin` of it, adds a push of `link_push` times the ee
  speed (scaled by how deep it is) along that point's way out of the box to the ee velocity. It steers the ee
  only and the controller places the links.
- barrier (detour, on unless `barrier` = 0): the twist is then replaced by the nearest one (least squares, the
  spin's change weighted by `spin_weight`, so that turning the ee is the cheaper way round) under which no link
  point's box clearance c falls faster than `barrier` * (c - `safe`), the rates predicted to first order from the
  link points' Jacobians with the joints moving as J_ee^+ of eq. (7) asks (the controller's particular solution,
  base coupling included), and the action is scaled rather than clipped, which keeps the bounds of the points
  farther than `safe`. The nullspace motion and the controller's lag are not predicted; with `momentum` > 0 the
  bound rises by `momentum` times the rate at which a point's clearance falls now (its Jacobian times the joint
  velocities), so that a point the lagging controller still carries toward the box is commanded away.
- shield: that barrier alone on any policy's action, with `momentum` 1, a safety filter (`EnvConfig.shield` puts
  it before every task-2 step; `eval.py --shield`).
- shielded_line: the straight line through the shield, a teacher that leaves the box to the filter
  (`train.task2_teacher`); shielded_reach: the same with the manipulability spin (REACH_SPIN).
"""

import jax
import jax.numpy as jnp
import jaxlie

from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import tasks

GAIN = 2.0  # 1/s: the straight line's
BARRIER, SAFE = 2.0, 0.1  # 1/s, m: the shield's barrier on the box (off when BARRIER is 0), measured in RESULTS.md
SPIN_WEIGHT = 0.1  # the shield's barrier changes the spin (rad/s) at this weight against the velocity (m/s)
MOMENTUM = 1.0  # the shield's bound rises by this times the rate at which a point nears the box now (RESULTS.md)
REACH_SPIN = 0.5  # rad/s: shielded_reach's manipulability spin at its full ramp (RESULTS.md, "The manipulability spin")
# The detour's settings (1/s, m, ee speeds, 1/s, 1/s, m, -): of 64 drawn, the best on seed 0's 256 first task-2
# scenes, and on seed 1's, held out, 0.805 success against 0.648 for its earlier ones (gain 2, margin 0.12,
# link_push 2, turn 1 and the shield's barrier): RESULTS.md, "The detour's family".
DETOUR = {"gain": 3.3, "margin": 0.0707, "link_push": 3.02, "turn": 0.344, "barrier": BARRIER, "safe": 0.0828,
          "spin_weight": 0.0798}
SWEEPS = 100  # passes of Hildreth's method over the barrier's constraints


def straight_line(env: E.Env, gain: float = GAIN, reach_spin: float = 0.0):
    """act(state) -> action for one env: the ee straight at the capture point (with the manipulability spin where
    `reach_spin` > 0)."""

    def act(state: E.State) -> jnp.ndarray:
        ee = K.forward_kinematics(env.robot, state.data.qpos)[-1]
        error_in_ee = ee[:3, :3].T @ (state.task.capture_pos - ee[:3, 3])
        spin = ee[:3, :3].T @ manipulability_spin(env, state.data.qpos, reach_spin) if reach_spin > 0 else jnp.zeros(3)
        return jnp.clip(jnp.concatenate([gain * error_in_ee / env.cfg.max_linear_twist,
                                         spin / env.cfg.max_angular_twist]), -1.0, 1.0)

    return act


def manipulability_spin(env: E.Env, qpos: jnp.ndarray, rate: float) -> jnp.ndarray:
    """The world spin (3,) along which lambda of eqs. (12)-(14) rises fastest when the joints move as J_ee^+ of
    eq. (7) asks (unit spin times dlambda/dphi J_ee^+), at `rate` rad/s times a ramp from 0 at lambda = 2 lambda_lim
    to 1 at lambda_lim."""
    lam, grad, jac = K.manipulability_and_gradient(env.robot, qpos)
    rise = (jnp.linalg.pinv(jac).T @ grad)[3:]
    lim = env.ctrl_cfg.lambda_lim
    ramp = jnp.clip((2.0 * lim - lam) / lim, 0.0, 1.0)
    return rate * ramp * rise / jnp.maximum(jnp.linalg.norm(rise), 1e-12)


def arm_jacobians(env: E.Env, d):
    """The ee Jacobian J (6, n), world [v; w] per arm joint rate with the base moving as the zero-momentum coupling
    of eqs. (4)-(5) moves it, and the Jacobians (7 n_L, 3, n) of the link points of eq. (33) of the same kind.
    `d` holds the position stage of its qpos."""
    robot = env.robot
    j_bm = K.coupling_jacobian(robot, d)

    def points_and_pose(phi):
        frames = K.forward_kinematics(robot, K.coupled_qpos(robot, d.qpos, j_bm, phi))
        rot = frames[-1, :3, :3]
        return (E.link_points(frames[:, :3, 3], env.cfg.n_l), frames[-1, :3, 3], rot), rot

    (d_pts, d_ee, d_rot), rot = jax.jacfwd(points_and_pose, has_aux=True)(d.qpos[robot.idx.arm_qpos])
    spin = jnp.einsum("abj,cb->jac", d_rot, rot)  # dR/dphi_j R^T, skew (n, 3, 3)
    jac = jnp.concatenate([d_ee, K.vee(spin).T], axis=0)
    return jac, d_pts


def barrier_filter(u: jnp.ndarray, rows: jnp.ndarray, bounds: jnp.ndarray) -> jnp.ndarray:
    """argmin |x - u|^2 subject to rows @ x >= bounds, by Hildreth's dual coordinate ascent (SWEEPS passes)."""
    norms = jnp.maximum(jnp.sum(rows**2, axis=1), 1e-12)

    def sweep(_, carry):
        x, dual = carry
        for k in range(rows.shape[0]):  # unrolled: one device loop iteration per pass
            new = jnp.maximum(0.0, dual[k] + (bounds[k] - rows[k] @ x) / norms[k])
            x, dual = x + (new - dual[k]) * rows[k], dual.at[k].set(new)
        return x, dual

    return jax.lax.fori_loop(0, SWEEPS, sweep, (u, jnp.zeros(rows.shape[0])))[0]


def clearance_rates(env: E.Env, d, outward: jnp.ndarray):
    """The rates (7 n_L, 6) per world ee twist [v; w] of the link points' box clearances, from their gradients
    `outward` (7 n_L, 3), when the joints move as J_ee^+ of eq. (7) asks, the controller's particular solution; and
    the clearances' rates now (7 n_L,), from the arm's joint velocities in `d` (the base moving with them as eqs.
    (4)-(5) move it)."""
    jac, d_pts = arm_jacobians(env, d)
    outward = outward / jnp.maximum(jnp.linalg.norm(outward, axis=1, keepdims=True), 1e-9)
    now = jnp.einsum("kc,kcj,j->k", outward, d_pts, d.qvel[env.robot.idx.arm_qvel])
    return jnp.einsum("kc,kcj,js->ks", outward, d_pts, jnp.linalg.pinv(jac)), now


def barrier_action(env: E.Env, state: E.State, frames: jnp.ndarray, link_clear: jnp.ndarray, link_out: jnp.ndarray,
                   velocity: jnp.ndarray, spin: jnp.ndarray, barrier: float, safe: float, spin_weight: float,
                   momentum: float = 0.0) -> jnp.ndarray:
    """The action (ee frame, scaled into [-1, 1]) of the world twist [velocity; spin] filtered so that no link point's
    clearance c (`link_clear`, gradients `link_out`) falls faster than barrier * (c - safe) - momentum * r, to first
    order, where r is the rate at which c falls now: a point the lagging controller still carries toward the box is
    commanded away in proportion to that approach."""
    rows, now = clearance_rates(env, state.data, link_out)
    scale = jnp.array([1.0] * 3 + [spin_weight] * 3)  # |x - u|^2 weighs the spin's change by spin_weight^2
    bounds = -barrier * (link_clear - safe) + momentum * jnp.maximum(-now, 0.0)
    twist = barrier_filter(jnp.concatenate([velocity, spin]) * scale, rows / scale, bounds) / scale
    rot = frames[-1, :3, :3]
    action = jnp.concatenate([rot.T @ twist[:3] / env.cfg.max_linear_twist,
                              rot.T @ twist[3:] / env.cfg.max_angular_twist])
    return action / jnp.maximum(1.0, jnp.max(jnp.abs(action)))  # scaled, not clipped per axis: keeps bounds <= 0


def link_clearances(env: E.Env, state: E.State, frames: jnp.ndarray):
    """The box clearances of the link points of eq. (33) (7 n_L,) and their gradients (7 n_L, 3)."""
    t = state.task
    pts = E.link_points(frames[:, :3, 3], env.cfg.n_l)
    return jax.vmap(jax.value_and_grad(tasks.box_distance), (0, None, None, None))(
        pts, t.debris_pos, t.debris_quat, env.cfg.task.box_half_size)


def shield(env: E.Env, barrier: float = BARRIER, safe: float = SAFE, spin_weight: float = SPIN_WEIGHT,
           momentum: float = MOMENTUM):
    """filter(state, action) -> action for one env: any policy's action (clipped to [-1, 1]) through the detour's
    barrier, a safety filter on the arm's clearance of the box (task 2)."""

    def filter_action(state: E.State, action: jnp.ndarray) -> jnp.ndarray:
        frames = K.forward_kinematics(env.robot, state.data.qpos)
        rot, twist = frames[-1, :3, :3], jnp.clip(action, -1.0, 1.0) * env.twist_scale
        link_clear, link_out = link_clearances(env, state, frames)
        return barrier_action(env, state, frames, link_clear, link_out, rot @ twist[:3], rot @ twist[3:], barrier,
                              safe, spin_weight, momentum)

    return filter_action


def detour(env: E.Env, gain: float = DETOUR["gain"], margin: float = DETOUR["margin"],
           link_push: float = DETOUR["link_push"], turn: float = DETOUR["turn"], barrier: float = DETOUR["barrier"],
           safe: float = DETOUR["safe"], spin_weight: float = DETOUR["spin_weight"], momentum: float = 0.0):
    """act(state) -> action for one env: the task-2 planner of the module docstring."""
    half = env.cfg.task.box_half_size
    front = half[0] + env.cfg.task.capture_standoff  # capture point's height over the box centre along the normal

    def act(state: E.State) -> jnp.ndarray:
        frames = K.forward_kinematics(env.robot, state.data.qpos)
        ee, t = frames[-1], state.task
        p = ee[:3, 3]
        normal = jaxlie.SO3(t.debris_quat).as_matrix()[:, 0]
        in_front = (p - t.debris_pos) @ normal >= front
        goal = jnp.where(in_front, t.capture_pos, t.capture_pos + margin * normal)
        velocity = gain * (goal - p)
        clearance, outward = jax.value_and_grad(tasks.box_distance)(p, t.debris_pos, t.debris_quat, half)
        outward = outward / jnp.maximum(jnp.linalg.norm(outward), 1e-9)
        speed = jnp.linalg.norm(velocity)
        slide = velocity - jnp.minimum(velocity @ outward, 0.0) * outward
        slide = slide + speed * jnp.clip((margin - clearance) / margin, 0.0, 1.0) * outward
        velocity = jnp.where(in_front | (clearance > margin), velocity, slide)
        link_clear, link_out = link_clearances(env, state, frames)
        i = jnp.argmin(link_clear)
        push = link_push * speed * jnp.clip((margin - link_clear[i]) / margin, 0.0, 1.0)
        velocity = velocity + push * link_out[i] / jnp.maximum(jnp.linalg.norm(link_out[i]), 1e-9)
        spin = turn * jnp.cross(ee[:3, 2], -outward)  # the tool axis toward the box, the wrist away from it
        if barrier > 0:  # no link point's clearance c falls faster than barrier * (c - safe), to first order
            return barrier_action(env, state, frames, link_clear, link_out, velocity, spin, barrier, safe, spin_weight,
                                  momentum)
        return jnp.clip(jnp.concatenate([ee[:3, :3].T @ velocity / env.cfg.max_linear_twist,
                                         ee[:3, :3].T @ spin / env.cfg.max_angular_twist]), -1.0, 1.0)

    return act


def shielded(env: E.Env, act, momentum: float = MOMENTUM):
    """act(state) -> action for one env: the policy `act`'s action through the shield."""
    safety = shield(env, momentum=momentum)
    return lambda state: safety(state, act(state))


def shielded_line(env: E.Env):
    """act(state) -> action for one env: the straight line at the capture point through the shield."""
    return shielded(env, straight_line(env))


def shielded_reach(env: E.Env):
    """act(state) -> action for one env: the straight line with the manipulability spin through the shield."""
    return shielded(env, straight_line(env, reach_spin=REACH_SPIN))


# train.task2_teacher's choices
TEACHERS = {"detour": detour, "shielded_line": shielded_line, "shielded_reach": shielded_reach}
