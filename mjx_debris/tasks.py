"""The two training tasks of Section V: where the capture point and the debris box are, and how they move.

Task 1 (Section V.A): no obstacle. The capture point walks randomly at 0.02 m/s inside the region the
arm can reach of a ball around the ee position at the dexterous HOME configuration (the workspace centre):
the workspace ball of `workspace_radius` intersected with the reach ball of `reach_radius` around the
shoulder (joint 2), since "the capture point is always initialized within the manipulator workspace"
(Section V). With the default 0.2 m workspace ball the reach ball contains it. Every agent step the
direction of the velocity is perturbed by a Gaussian and renormalised, and where a step would leave either
ball the velocity is mirrored about that ball's normal. The capture frame keeps the identity orientation (no reward
depends on it). The debris box is parked far away (PARKED) and is ignored.

Task 2 (Section V.B): the capture point is static and rigidly attached to a rectangular box. It sits on a
standoff of `capture_standoff` m in front of the box's +x face (a grapple fixture), so the ee can come within
zeta of the point without its link points touching the box. The face normal n makes an angle beta in
`face_angle` with the direction from the capture point back to the start ee, so the box lies partly across the
straight line from the start ee to the point. `candidates` such placements are drawn and the first valid one
is kept. Valid in both families: the arm's link points and the ee clear the box by `clearance`, the point is
within `reach_radius` of the shoulder (joint 2), and the box stays out of the spacecraft base. The two scene
families (`family`) differ in how the box obscures the path:
- "partial" (default; the paper's "rotated to partially obscure the path"): the point lies anywhere on the face up
  to `lateral_offset` of its half extents from the face centre, and inside task 1's workspace ball (where the
  frozen Q_c trained). Each scene first draws whether its straight segment start-ee -> point passes through the box
  (a share `through_share` of the scenes) or beside it, within `near_distance` of the box; where no candidate is of
  that kind, one of the other kind is taken.
- "behind" (the harder family of the first experiments): the point faces away at the face centre and the segment
  always passes through the box (unless `line_blocked` is off); with `box_beyond_ee` the box centre is farther
  from the shoulder than the start ee. `BEHIND` holds its geometry.
`TaskState.blocked` says whether a valid placement was found.
Poses are [wxyz] quaternions and world-frame positions throughout.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, get_args

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
from flax import struct

PARKED = (0.0, 0.0, -10.0)  # where task 1 keeps the unused debris box (m, world)


def grid_size(n_o: int) -> int | None:
    """m such that the surface of an m x m x m grid has n_o points (m^3 - (m-2)^3), else None: the b_k
    layout of eq. (32)."""
    for m in range(2, 32):
        if m**3 - (m - 2) ** 3 == n_o:
            return m
    return None


Family = Literal["partial", "behind"]
FAMILIES = get_args(Family)


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """Task geometry. The paper gives only the 0.02 m/s speed; the rest are choices documented here."""

    capture_speed: float = 0.02  # task 1 capture point speed (m/s, Section V.A)
    walk_turn: float = 0.5  # std of the Gaussian added to the unit velocity direction per agent step
    # task 1: ball around the workspace centre the point stays in (m); the partial family's task-2 points lie in it
    workspace_radius: float = 0.35
    box_half_size: tuple[float, float, float] = (0.15, 0.25, 0.1)  # debris box half extents (m), as in the MJCF
    n_o: int = 26  # surface points T_k: the surface of an m^3 grid, 26 = corners + edge midpoints + face centres
    capture_standoff: float = 0.1  # task 2: capture point distance from the box face (m)
    capture_distance: tuple[float, float] = (0.2, 0.35)  # task 2: start ee -> capture point (m)
    face_angle: tuple[float, float] = (1.8, 2.4)  # task 2: beta, angle between face normal and point -> ee (rad)
    reach_radius: float = 0.85  # both tasks: capture point within this of the shoulder (joint 2; full stretch 0.946 m)
    clearance: float = 0.08  # task 2: start arm points and ee at least this far from the box (m)
    candidates: int = 512  # task-2 placements (task 1: start points) drawn per reset, the first valid is used
    family: Family = "partial"  # task-2 scenes (module docstring)
    through_share: float = 0.25  # partial: the share of scenes whose straight segment passes through the box
    near_distance: float = 0.05  # partial: how close the others' segment comes to the box (m)
    lateral_offset: float = 0.9  # partial: the point's offset from the face centre, as a fraction of its half extents
    # behind: the straight segment start ee -> capture point must pass through the box; off, the box may also lie
    # beside it
    line_blocked: bool = True
    # task 2: the box centre must lie farther from the shoulder (joint 2) than the start ee, so the debris is out in
    # front of the arm, not between its links and the spacecraft (RESULTS.md, "Where the box sits")
    box_beyond_ee: bool = False

    def problems(self) -> list[str]:
        out = []
        for name in ("capture_speed", "workspace_radius", "capture_standoff", "reach_radius", "clearance"):
            if not getattr(self, name) > 0:
                out.append(f"env.task.{name}={getattr(self, name)}: must be > 0")
        if not self.walk_turn >= 0:
            out.append(f"env.task.walk_turn={self.walk_turn}: must be >= 0")
        if len(self.box_half_size) != 3 or not all(h > 0 for h in self.box_half_size):
            out.append(f"env.task.box_half_size={self.box_half_size}: must be three values > 0")
        if grid_size(self.n_o) is None:
            out.append(f"env.task.n_o={self.n_o}: must be m^3 - (m-2)^3 for an integer m >= 2 (8, 26, 56, 98, ...)")
        for name in ("capture_distance", "face_angle"):
            lo_hi = getattr(self, name)
            if len(lo_hi) != 2 or not 0 < lo_hi[0] <= lo_hi[1]:
                out.append(f"env.task.{name}={lo_hi}: must be (low, high) with 0 < low <= high")
        if not self.candidates >= 1:
            out.append(f"env.task.candidates={self.candidates}: must be >= 1")
        if self.family not in FAMILIES:
            out.append(f"env.task.family={self.family!r}: must be one of {', '.join(FAMILIES)}")
        if not 0.0 <= self.through_share <= 1.0:
            out.append(f"env.task.through_share={self.through_share}: must be in [0, 1]")
        if not self.near_distance > 0:
            out.append(f"env.task.near_distance={self.near_distance}: must be > 0")
        if not 0.0 <= self.lateral_offset <= 1.0:
            out.append(f"env.task.lateral_offset={self.lateral_offset}: must be in [0, 1]")
        return out


# The behind family as the first experiments drew it (and --preset shielded-behind trains on): points 0.40-0.55 m out,
# the capture face turned 115-160 deg away, task 1 in a 0.2 m ball
BEHIND = {"family": "behind", "workspace_radius": 0.2, "capture_distance": (0.4, 0.55), "face_angle": (2.0, 2.8),
          "candidates": 128}


@struct.dataclass
class TaskState:
    capture_pos: jnp.ndarray  # P_tar (3,)
    capture_vel: jnp.ndarray  # v_tar (3,); omega_tar is zero in both tasks
    capture_quat: jnp.ndarray  # orientation of the capture frame, wxyz (4,)
    debris_pos: jnp.ndarray  # P_o, centre of the box (3,)
    debris_quat: jnp.ndarray  # box orientation g_o, wxyz (4,)
    blocked: jnp.ndarray  # task 2: a valid placement (module docstring) was found ()


def surface_offsets(half_size, n_o: int) -> np.ndarray:
    """b_k of eq. (32): the n_o points of an m^3 grid on the box surface, in the box frame (n_o, 3)."""
    m = grid_size(n_o)
    u = np.linspace(-1.0, 1.0, m)
    grid = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    surface = grid[np.abs(grid).max(axis=1) == 1.0]
    return (surface * np.asarray(half_size)).astype(np.float32)


def surface_points(pos: jnp.ndarray, quat: jnp.ndarray, offsets: jnp.ndarray) -> jnp.ndarray:
    """Eq. (32): T_k = g_o b_k for the box pose (pos, wxyz quat), (n_o, 3)."""
    return offsets @ jaxlie.SO3(quat).as_matrix().T + pos


def box_distance(x: jnp.ndarray, pos: jnp.ndarray, quat: jnp.ndarray, half_size) -> jnp.ndarray:
    """Signed distance of points x (..., 3) to the box surface (negative inside); the exact counterpart
    of the point distances of eqs. (37)-(38), used to place the task-2 box (Section V.B)."""
    local = jnp.abs((x - pos) @ jaxlie.SO3(quat).as_matrix()) - jnp.asarray(half_size)
    squared = jnp.sum(jnp.maximum(local, 0.0) ** 2, axis=-1)
    outside = jnp.where(squared > 0, jnp.sqrt(jnp.where(squared > 0, squared, 1.0)), 0.0)  # finite gradient inside
    return outside + jnp.minimum(local.max(axis=-1), 0.0)


def segment_hits_box(a: jnp.ndarray, b: jnp.ndarray, pos: jnp.ndarray, quat: jnp.ndarray, half_size) -> jnp.ndarray:
    """Whether the segment a -> b passes through the box (slab test in the box frame); the 'partially
    obscures the path' condition of Section V.B."""
    rot = jaxlie.SO3(quat).as_matrix()
    p0, d = (a - pos) @ rot, (b - a) @ rot
    h = jnp.asarray(half_size)
    safe = jnp.where(jnp.abs(d) > 1e-9, d, 1e-9)
    t1, t2 = (-h - p0) / safe, (h - p0) / safe
    t_in = jnp.max(jnp.where(jnp.abs(d) > 1e-9, jnp.minimum(t1, t2), -jnp.inf))
    t_out = jnp.min(jnp.where(jnp.abs(d) > 1e-9, jnp.maximum(t1, t2), jnp.inf))
    inside_parallel = jnp.all(jnp.where(jnp.abs(d) > 1e-9, True, jnp.abs(p0) <= h))
    return inside_parallel & (t_in <= t_out) & (t_out >= 0.0) & (t_in <= 1.0)


def _unit(v: jnp.ndarray) -> jnp.ndarray:
    return v / jnp.maximum(jnp.linalg.norm(v), 1e-12)


def _random_unit(key: jax.Array) -> jnp.ndarray:
    return _unit(jax.random.normal(key, (3,)))


def init_task1(key: jax.Array, cfg: TaskConfig, center: jnp.ndarray, shoulder: jnp.ndarray) -> TaskState:
    """Task 1 start (Section V.A): capture point uniform in the workspace ball within reach of the shoulder (the
    first of `cfg.candidates` uniform ball points that is; the centre if none is), velocity of speed 0.02 m/s in a
    random direction, identity orientation; debris parked."""
    k_dir, k_rad, k_vel = jax.random.split(key, 3)
    radius = cfg.workspace_radius * jax.random.uniform(k_rad, (cfg.candidates, 1)) ** (1.0 / 3.0)
    points = center + radius * jax.vmap(_random_unit)(jax.random.split(k_dir, cfg.candidates))
    in_reach = jnp.linalg.norm(points - shoulder, axis=1) <= cfg.reach_radius
    return TaskState(
        capture_pos=jnp.where(in_reach.any(), points[jnp.argmax(in_reach)], center),
        capture_vel=cfg.capture_speed * _random_unit(k_vel),
        capture_quat=jnp.array([1.0, 0.0, 0.0, 0.0]),
        debris_pos=jnp.asarray(PARKED, jnp.float32),
        debris_quat=jnp.array([1.0, 0.0, 0.0, 0.0]),
        blocked=jnp.array(False),
    )


def _mirror_leaving(vel: jnp.ndarray, pos: jnp.ndarray, dt: float, center: jnp.ndarray, radius: float) -> jnp.ndarray:
    """vel mirrored about the normal of the ball (center, radius) where the step pos + vel dt leaves it."""
    moved = pos + vel * dt
    normal = _unit(moved - center)
    leaving = (jnp.linalg.norm(moved - center) > radius) & (vel @ normal > 0)
    return jnp.where(leaving, vel - 2.0 * (vel @ normal) * normal, vel)


def advance_task1(key: jax.Array, cfg: TaskConfig, state: TaskState, center: jnp.ndarray, shoulder: jnp.ndarray,
                  dt: float) -> TaskState:
    """Task 1 random walk at 0.02 m/s (Section V.A) over one control period dt: turn the velocity
    direction, mirror it at the workspace ball and at the reach ball, move the point (speed stays capture_speed)."""
    direction = _unit(_unit(state.capture_vel) + cfg.walk_turn * jax.random.normal(key, (3,)))
    vel = _mirror_leaving(cfg.capture_speed * direction, state.capture_pos, dt, center, cfg.workspace_radius)
    vel = _mirror_leaving(vel, state.capture_pos, dt, shoulder, cfg.reach_radius)
    return state.replace(capture_pos=state.capture_pos + vel * dt, capture_vel=vel)


def _placement(key: jax.Array, cfg: TaskConfig, start_ee: jnp.ndarray):
    """One task-2 candidate: capture point, box centre and box quaternion."""
    k_u, k_dist, k_w, k_beta, k_roll = jax.random.split(key, 5)
    k_offset = jax.random.fold_in(key, 5)  # (a sixth split would change the behind family's draws)
    u = _random_unit(k_u)  # start ee -> capture point
    point = start_ee + jax.random.uniform(k_dist, minval=cfg.capture_distance[0], maxval=cfg.capture_distance[1]) * u
    w = _unit(jnp.cross(u, _random_unit(k_w)))
    beta = jax.random.uniform(k_beta, minval=cfg.face_angle[0], maxval=cfg.face_angle[1])
    normal = -jnp.cos(beta) * u + jnp.sin(beta) * w  # angle beta with -u
    y0 = _unit(jnp.cross(normal, w))
    roll = jax.random.uniform(k_roll, maxval=2 * jnp.pi)
    y = jnp.cos(roll) * y0 + jnp.sin(roll) * jnp.cross(normal, y0)
    z = jnp.cross(normal, y)
    rot = jnp.stack([normal, y, z], axis=1)
    centre = point - (cfg.box_half_size[0] + cfg.capture_standoff) * normal
    if cfg.family == "partial":  # the point anywhere on the face, not only at its centre
        offset = cfg.lateral_offset * jax.random.uniform(k_offset, (2,), minval=-1.0, maxval=1.0)
        centre = centre - offset[0] * cfg.box_half_size[1] * y - offset[1] * cfg.box_half_size[2] * z
    return point, centre, jaxlie.SO3.from_matrix(rot).wxyz


def segment_box_distance(a: jnp.ndarray, b: jnp.ndarray, pos: jnp.ndarray, quat: jnp.ndarray, half_size,
                         samples: int = 33) -> jnp.ndarray:
    """The smallest signed distance (`box_distance`) of the segment a -> b to the box, over `samples` evenly spaced
    points (1 cm apart on a 0.32 m segment): how near the straight path comes to the box (Section V.B)."""
    t = jnp.linspace(0.0, 1.0, samples)[:, None]
    return box_distance(a + t * (b - a), pos, quat, half_size).min()


def init_task2(key: jax.Array, cfg: TaskConfig, start_ee: jnp.ndarray, shoulder: jnp.ndarray,
               link_points: jnp.ndarray, base_half: float, center: jnp.ndarray) -> TaskState:
    """Task 2 start (Section V.B): static capture point on the rotated box that lies across or beside the line from
    the start ee; the first valid of `cfg.candidates` placements of `cfg.family` (module docstring), drawn from `key`;
    `center`: task 1's workspace centre."""
    through = jax.random.uniform(jax.random.fold_in(key, 1)) < cfg.through_share  # partial: this scene's kind
    points, centres, quats = jax.vmap(lambda k: _placement(k, cfg, start_ee))(jax.random.split(key, cfg.candidates))
    offsets = jnp.asarray(surface_offsets(cfg.box_half_size, 98))  # a denser grid for the base check
    arm = jnp.concatenate([link_points, start_ee[None]])
    start_reach = jnp.linalg.norm(start_ee - shoulder)

    def valid(point, centre, quat):
        clear = box_distance(arm, centre, quat, cfg.box_half_size).min() > cfg.clearance
        reach = jnp.linalg.norm(point - shoulder) <= cfg.reach_radius
        outside_base = jnp.abs(surface_points(centre, quat, offsets)).max(axis=1).min() > base_half + 0.05
        ok = clear & reach & outside_base
        hits = segment_hits_box(start_ee, point, centre, quat, cfg.box_half_size)
        if cfg.family == "partial":  # (valid if it passes through, valid if it passes near)
            near = segment_box_distance(start_ee, point, centre, quat, cfg.box_half_size) <= cfg.near_distance
            ok &= jnp.linalg.norm(point - center) <= cfg.workspace_radius
            return jnp.stack([ok & hits, ok & near & ~hits])
        if cfg.line_blocked:
            ok &= hits
        if cfg.box_beyond_ee:
            ok &= jnp.linalg.norm(centre - shoulder) > start_reach
        return ok

    ok = jax.vmap(valid)(points, centres, quats)
    if cfg.family == "partial":  # this scene's kind, or the other where no candidate is of it
        use_through = jnp.where(through, ok[:, 0].any(), ~ok[:, 1].any())
        ok = jnp.where(use_through, ok[:, 0], ok[:, 1])
    i = jnp.argmax(ok)
    return TaskState(capture_pos=points[i], capture_vel=jnp.zeros(3), capture_quat=quats[i], debris_pos=centres[i],
                     debris_quat=quats[i], blocked=ok[i])
