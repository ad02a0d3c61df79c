"""Scripted ee-twist policies that know the task: the straight line to the capture point, and a detour round
the debris box (task 2). `benchmarks/scripted_baseline.py` measures them; `train.task2_demo_epochs` collects
task-2 demonstrations with the detour.

Both send the ee body twist a proportional law asks for: linear part gain * (goal - P_ee) in the ee frame, in
units of env.max_linear_twist and clipped to [-1, 1]; angular part zero, unless the detour's `turn` > 0 turns the
tool axis (the ee's z) toward the box's point nearest the ee, at `turn` (1/s) times the sine of their angle. That
keeps the wrist on the far side of the ee from the box, and at the capture point it aims the tool into the capture
face.
- straight: goal = P_tar, the box ignored.
- detour: while the ee is behind the plane of the capture face, the goal is a waypoint `margin` in front of P_tar
  along the face normal, and within `margin` of the box the part of the velocity that points into the box is
  replaced by a push out of it, so the ee slides round; once in front of that plane it goes straight to P_tar.
  The arm point of eq. (33) nearest the box, when within `margin` of it, adds a push of `link_push` times the ee
  speed (scaled by how deep it is) along that point's way out of the box to the ee velocity. It steers the ee
  only and the controller places the links.
"""

import jax
import jax.numpy as jnp
import jaxlie

from mjx_debris import env as E
from mjx_debris import kinematics as K
from mjx_debris import tasks

GAIN, MARGIN, LINK_PUSH, TURN = 2.0, 0.12, 2.0, 1.0  # 1/s, m, ee speeds, 1/s: the settings measured in RESULTS.md


def straight_line(env: E.Env, gain: float = GAIN):
    """act(state) -> action for one env: the ee straight at the capture point."""

    def act(state: E.State) -> jnp.ndarray:
        ee = K.forward_kinematics(env.robot, state.data.qpos)[-1]
        error_in_ee = ee[:3, :3].T @ (state.task.capture_pos - ee[:3, 3])
        return jnp.concatenate([jnp.clip(gain * error_in_ee / env.cfg.max_linear_twist, -1.0, 1.0), jnp.zeros(3)])

    return act


def detour(env: E.Env, gain: float = GAIN, margin: float = MARGIN, link_push: float = LINK_PUSH, turn: float = TURN):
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
        pts = E.link_points(frames[:, :3, 3], env.cfg.n_l)
        link_clear, link_out = jax.vmap(jax.value_and_grad(tasks.box_distance), (0, None, None, None))(
            pts, t.debris_pos, t.debris_quat, half)
        i = jnp.argmin(link_clear)
        push = link_push * speed * jnp.clip((margin - link_clear[i]) / margin, 0.0, 1.0)
        velocity = velocity + push * link_out[i] / jnp.maximum(jnp.linalg.norm(link_out[i]), 1e-9)
        spin = turn * jnp.cross(ee[:3, 2], -outward)  # the tool axis toward the box, the wrist away from it
        return jnp.concatenate([jnp.clip(ee[:3, :3].T @ velocity / env.cfg.max_linear_twist, -1.0, 1.0),
                                jnp.clip(ee[:3, :3].T @ spin / env.cfg.max_angular_twist, -1.0, 1.0)])

    return act
