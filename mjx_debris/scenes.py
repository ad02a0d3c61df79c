"""What the task-2 scenes look like, measured on the envs' own resets: how the debris box obscures the straight path
(Section V.B, "rotated to partially obscure the path"), and whether task 1 trained the frozen capture critic Q_c
where task 2 queries it (its capture points and start-to-target distances cover task 2's)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np

from mjx_debris import kinematics as K
from mjx_debris import tasks
from mjx_debris.env import Env

NEAR = 0.05  # m: "comes near the box" and "near a task-1 capture point" (the collision distance k_o5 of eq. 38)


def resets(env: Env, key: jax.Array, n: int) -> dict:
    """The geometry of `n` fresh episodes of `env` (its `start_scene`, no physics): start ee, capture point, box."""

    def one(k):
        qpos, t = env.start_scene(k)
        return {"start_ee": K.forward_kinematics(env.robot, qpos)[-1, :3, 3], "capture": t.capture_pos,
                "box_pos": t.debris_pos, "box_quat": t.debris_quat, "valid": t.blocked}

    return jax.device_get(jax.jit(jax.vmap(one))(jax.random.split(key, n)))


def obstruction(env2: Env, scenes: dict) -> dict:
    """How task-2 `scenes` (`resets` of a task-2 env) obscure the straight segment start ee -> capture point: the
    shares of the valid ones whose segment passes through the box, or comes within NEAR of it (through included),
    the median share of the segment inside the box, and the share whose start ee lies on the capture face's side."""
    half = env2.cfg.task.box_half_size
    valid = np.asarray(scenes["valid"], bool)
    a, b, pos, quat = (jnp.asarray(scenes[k]) for k in ("start_ee", "capture", "box_pos", "box_quat"))
    through = np.asarray(jax.vmap(lambda *x: tasks.segment_hits_box(*x, half))(a, b, pos, quat))
    nearest = np.asarray(jax.vmap(lambda *x: tasks.segment_box_distance(*x, half))(a, b, pos, quat))
    t = jnp.linspace(0.0, 1.0, 101)[:, None]
    inside = np.asarray(jax.vmap(lambda a, b, p, q: jnp.mean(tasks.box_distance(a + t * (b - a), p, q, half) < 0))(
        a, b, pos, quat))
    normal = np.asarray(jax.vmap(lambda q: jaxlie.SO3(q).as_matrix()[:, 0])(quat))
    face_plane = np.asarray(pos) + half[0] * normal
    in_front = np.sum((np.asarray(a) - face_plane) * normal, axis=1) > 0
    v = valid
    return {"scenes": int(valid.size), "valid": float(valid.mean()), "through": float(through[v].mean()),
            "within_near": float((nearest[v] <= NEAR).mean()), "median_inside": float(np.median(inside[v])),
            "start_in_front_of_face": float(in_front[v].mean())}


def support(task1: dict, task2: dict) -> dict:
    """Whether task 1's resets cover task 2's valid ones: the share of task-2 capture points within NEAR of some
    task-1 capture point, and of task-2 start distances (start ee -> point) inside task 1's [min, max]."""
    valid = np.asarray(task2["valid"], bool)
    p1, p2 = np.asarray(task1["capture"]), np.asarray(task2["capture"])[valid]
    nearest = np.sqrt(((p2[:, None, :] - p1[None, :, :]) ** 2).sum(-1)).min(axis=1)
    d1 = np.linalg.norm(np.asarray(task1["capture"]) - np.asarray(task1["start_ee"]), axis=1)
    d2 = np.linalg.norm(p2 - np.asarray(task2["start_ee"])[valid], axis=1)
    return {"task1_resets": int(len(p1)), "points_near_task1": float((nearest <= NEAR).mean()),
            "start_distance_task1": [float(d1.min()), float(d1.max())],
            "start_distance_task2": [float(d2.min()), float(d2.max())],
            "start_distances_inside": float(((d2 >= d1.min()) & (d2 <= d1.max())).mean())}
