"""The debris-capture environment (paper Section IV.A-B, Section V): pure reset/step over a State pytree.

One agent step: action a in [-1, 1]^6 (through an action filter with EnvConfig.shield, task 2) -> ee body twist
V^B (scaled by max_linear_twist, max_angular_twist) -> target pose by eq. (29) from the current ee pose ->
`substeps` controller/physics steps (controller.control_period) -> capture point moves (tasks) -> observations
s_c (30), s_o (31)-(33) -> reward terms (34)-(38) -> terminated / truncated -> auto-reset of finished instances
inside `step` (`step_batch`: of a batch, building fresh episodes only for the instances that finished; the
same states).

Choices the paper leaves open (docs/environment.md):
- theta_ee, theta_tar in s_c are jaxlie roll-pitch-yaw angles (R = Rz(yaw) Ry(pitch) Rx(roll)) of the
  orientation relative to the ee orientation at HOME (`Env.reference`), in the paper's layout. Relative to
  the world the HOME ee has roll = yaw = pi, right on the +-pi wrap, so world angles would flip sign across
  the start distribution; relative ones are 0 at HOME. They still wrap at +-pi and are singular at
  pitch = +-pi/2 away from HOME (known limitation).
- v_ee, omega_ee are world-frame, from MuJoCo's site Jacobian times qvel (base motion included).
- lambda in r_c3 (36) is the smallest manipulability over the control period's substeps.
- Link points L_ij (33) use P_1..P_7 of the joint frames and the ee site as P_8 (n = 7 links).
- Task 1 never terminates on contact (Section V.A); `success` = the ee came within zeta at least once in
  the episode; r_o1 = r_o2 = 0 (no obstacle). Task 2 terminates on capture (success) and on collision,
  min |L_ij - T_k| <= k_o5 (failure; a step with both counts as a failure).
- Self-collision: min distance between points of links i, k with |i - k| >= 2 below
  self_collision_distance; counted in metrics, it ends the episode only if terminate_on_self_collision.
- An instance whose physics or observation is not finite is reset, counted in metrics['nan_resets'],
  flagged terminated with zero reward, and its final_obs is its last finite observation.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import jaxlie
import mujoco
import numpy as np
from flax import struct

from mjx_debris import controller as C
from mjx_debris import kinematics as K
from mjx_debris import tasks
from mjx_debris.model import Robot
from mujoco import mjx  # after model, which imports it without Warp's messages

HOME = (0.0, 0.7, 0.0, -1.4, 0.0, 0.9, 0.0)  # dexterous arm configuration the episodes start around
N_LINKS = 7
OBS_C_SIZE = 38  # eq. (30): 7 + 7 + 8 * 3
PRECISIONS = ("highest", "high", "default")  # jax.default_matmul_precision levels for EnvConfig.physics_precision
# Env.step_batch builds the fresh episodes of the finished envs in pools of ceil(batch / RESET_POOL_SHARE), each at
# the cost of that many envs; a batch whose episodes are spread out finishes batch / episode_steps a step: one pool.
RESET_POOL_SHARE = 32


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    control_period: float = 0.1  # Delta t of eq. (29), s; substeps = round(control_period / model timestep)
    episode_steps: int = 100  # agent steps per episode (10 s)
    max_linear_twist: float = 0.2  # m/s at |a| = 1
    max_angular_twist: float = 0.5  # rad/s at |a| = 1
    k_c1: float = 10.0  # eq. (34); at 1 the dense term (~0.02 per step of progress) drowned in critic noise
    k_c2: float = 10.0  # eq. (35)
    k_c3: float = 5.0  # eq. (36)
    k_c4: float = 0.02  # eq. (36) manipulability threshold
    k_o1: float = 1.0  # eq. (37)
    k_o2: float = 0.0  # eq. (37) distance offset (m)
    k_o3: float = 0.01  # eq. (37) width (m^2): the penalty is e^-1 of its peak 0.1 m beyond k_o2
    k_o4: float = 10.0  # eq. (38)
    k_o5: float = 0.05  # eq. (38) collision distance (m)
    zeta: float = 0.05  # capture sphere radius (m), eq. (35); the MJCF capture_sphere has this radius
    n_l: int = 3  # n_L points per link, eq. (33)
    start_perturbation: float = 0.2  # start angles uniform in HOME +- this (rad)
    self_collision_distance: float = 0.05  # m, between points of non-adjacent links
    terminate_on_self_collision: bool = False  # a self-collision also ends the episode (else it is only counted)
    # False: theta_tar in s_c is always the identity frame's value (task 1's constant), so the capture critic frozen
    # after task 1 reads task-2 states in distribution (docs/environment.md); no reward or success uses theta_tar
    observe_capture_orientation: bool = False
    # matmul precision of physics, controller and observations (jax.default_matmul_precision); the networks keep
    # the device default (TF32 on recent GPUs). No effect on CPU.
    physics_precision: str = "highest"
    # task 2: every action first passes planner.shield, the detour planner's barrier on the link points' box
    # clearance, a safety filter under any policy (not in the paper; docs/environment.md)
    shield: bool = False
    task: tasks.TaskConfig = tasks.TaskConfig()  # where the capture point and the debris box are (tasks.py)

    def problems(self) -> list[str]:
        out = []
        for name in ("control_period", "max_linear_twist", "max_angular_twist", "k_o3", "k_o5", "zeta",
                     "self_collision_distance"):
            if not getattr(self, name) > 0:
                out.append(f"env.{name}={getattr(self, name)}: must be > 0")
        for name in ("k_c1", "k_c2", "k_c3", "k_c4", "k_o1", "k_o2", "k_o4", "start_perturbation"):
            if not getattr(self, name) >= 0:
                out.append(f"env.{name}={getattr(self, name)}: must be >= 0")
        if not self.episode_steps >= 1:
            out.append(f"env.episode_steps={self.episode_steps}: must be >= 1")
        if not self.n_l >= 2:
            out.append(f"env.n_l={self.n_l}: must be >= 2")
        if self.physics_precision not in PRECISIONS:
            out.append(f"env.physics_precision={self.physics_precision!r}: must be one of {', '.join(PRECISIONS)}")
        return out + self.task.problems()


@struct.dataclass
class State:
    data: mjx.Data
    ctrl: C.ControllerState
    task: tasks.TaskState
    obs_c: jnp.ndarray  # s_c, eq. (30), (38,)
    obs_o: jnp.ndarray  # s_o, eq. (31), (3 + 7 n_L 3 + n_o 3,)
    rewards: dict  # r_c1, r_c2, r_c3, r_o1, r_o2 of the last step, eqs. (34)-(38)
    reward_c: jnp.ndarray  # r_c = r_c1 + r_c2 + r_c3
    reward_o: jnp.ndarray  # r_o = r_o1 + r_o2
    terminated: jnp.ndarray  # the last step ended the episode (no bootstrap)
    truncated: jnp.ndarray  # the last step hit episode_steps (bootstrap from final_obs)
    final_obs_c: jnp.ndarray  # observation after the last step, before any auto-reset
    final_obs_o: jnp.ndarray
    return_c: jnp.ndarray  # running episode returns and length of the current episode
    return_o: jnp.ndarray
    episode_length: jnp.ndarray
    success: jnp.ndarray  # current episode: captured (task 1: ever within zeta)
    final: dict  # return_c, return_o, length, success of the episode that ended at the last step
    steps: jnp.ndarray  # agent steps since the first reset
    key: jax.Array
    metrics: dict  # distance, manipulability, field_active, obstacle_distance, self_distance, self_collision,
    #                nan, nan_resets


def obs_o_size(cfg: EnvConfig) -> int:
    """Length of s_o, eq. (31): P_o, 7 n_L link points, n_o surface points."""
    return 3 + N_LINKS * cfg.n_l * 3 + cfg.task.n_o * 3


def link_points(joint_pos: jnp.ndarray, n_l: int) -> jnp.ndarray:
    """Eq. (33): L_ij = P_i + (j - 1)/n_L (P_{i+1} - P_i), i = 1..7, j = 1..n_L, from P_1..P_8 (8, 3).

    Returns (7 n_L, 3), link-major.
    """
    frac = jnp.arange(n_l) / n_l
    pts = joint_pos[:-1, None, :] + frac[None, :, None] * (joint_pos[1:] - joint_pos[:-1])[:, None, :]
    return pts.reshape(-1, 3)


def self_collision_mask(n_l: int) -> np.ndarray:
    """Pairs of the eq. (33) link points on non-adjacent links (|i - k| >= 2), (7 n_L, 7 n_L) bool: the
    self-collision check named in the paper's abstract (it has no equation)."""
    link = np.repeat(np.arange(N_LINKS), n_l)
    return np.abs(link[:, None] - link[None, :]) >= 2


def pairwise_distances(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """|a_i - b_k| for all pairs, (len a, len b); the distances of eqs. (37)-(38)."""
    return jnp.sqrt(jnp.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=-1) + 1e-12)


def reward_terms(cfg: EnvConfig, p_ee: jnp.ndarray, p_tar: jnp.ndarray, lam: jnp.ndarray, link_pts: jnp.ndarray,
                 surf_pts: jnp.ndarray, obstacle: bool) -> dict:
    """Eqs. (34)-(38), each term separately. `obstacle=False` (task 1) makes r_o1 = r_o2 = 0."""
    dist = jnp.linalg.norm(p_ee - p_tar)
    r = {"r_c1": -cfg.k_c1 * dist,
         "r_c2": cfg.k_c2 * (dist <= cfg.zeta).astype(jnp.float32),
         "r_c3": -cfg.k_c3 * (lam <= cfg.k_c4).astype(jnp.float32)}
    if obstacle:
        d = pairwise_distances(link_pts, surf_pts)
        r["r_o1"] = -cfg.k_o1 * jnp.max(jnp.exp(-((d - cfg.k_o2) ** 2) / cfg.k_o3))
        r["r_o2"] = -cfg.k_o4 * (jnp.min(d) <= cfg.k_o5).astype(jnp.float32)
    else:
        r["r_o1"] = jnp.zeros(())
        r["r_o2"] = jnp.zeros(())
    return r


def obstacle_return_floor(cfg: EnvConfig, gamma: float) -> float:
    """The lowest discounted return of r_o, eqs. (37)-(38): r_o1 >= -k_o1 at every step (time-outs bootstrap, so
    the sum runs on) and r_o2 = -k_o4 at most once (a collision ends the episode)."""
    return -(cfg.k_o1 / (1.0 - gamma) + cfg.k_o4)


def episode_end(cfg: EnvConfig, task: int, finite, dist, obstacle_dist, self_dist):
    """Termination of Section V (module docstring): returns (terminated, captured, self_collision).

    captured: ee within zeta (eq. 35) and, in task 2, no collision (eq. 38) at the same step. Task 1 ends
    only on non-finite physics (or self-collision if configured); task 2 also on capture and on collision.
    """
    collided = finite & (obstacle_dist <= cfg.k_o5) if task == 2 else jnp.array(False)
    captured = finite & (dist <= cfg.zeta) & ~collided
    self_collision = finite & (self_dist < cfg.self_collision_distance)
    terminated = ~finite | collided | (self_collision & cfg.terminate_on_self_collision)
    if task == 2:
        terminated = terminated | captured
    return terminated, captured, self_collision


def euler(rot: jaxlie.SO3) -> jnp.ndarray:
    """theta_ee / theta_tar of eq. (30): roll-pitch-yaw angles of a rotation (wrap at +-pi)."""
    rpy = rot.as_rpy_radians()
    return jnp.stack([rpy.roll, rpy.pitch, rpy.yaw])


def with_fresh(state: State, fresh: dict, combine) -> State:
    """`state` with every field that `fresh` (Env._fresh) holds replaced leaf by leaf by combine(old, new)."""
    return state.replace(**{name: jax.tree.map(combine, getattr(state, name), value) for name, value in fresh.items()})


class Env:
    """Pure reset/step closures over a robot and static configs; use jax.jit(env.step_batch) (or
    jax.jit(jax.vmap(env.step)), which builds a fresh episode for every instance at every step)."""

    def __init__(self, robot: Robot, cfg: EnvConfig, ctrl_cfg: C.ControllerConfig, task: int, action_filter=None):
        timestep = float(robot.mj.opt.timestep)
        self.substeps = max(1, round(cfg.control_period / timestep))
        bad = cfg.problems() + ctrl_cfg.problems() + ([] if task in (1, 2) else [f"env task={task}: must be 1 or 2"])
        if abs(self.substeps * timestep - cfg.control_period) > 1e-9:
            bad.append(f"env.control_period={cfg.control_period}: must be a multiple of the model timestep {timestep}")
        self.home = jnp.asarray(HOME, jnp.float32)
        self.data0 = mjx.make_data(robot.mjx)
        home_frames = K.forward_kinematics(robot, self.data0.qpos.at[robot.idx.arm_qpos].set(self.home))
        self.center = home_frames[-1, :3, 3]  # task 1 workspace centre: the ee at HOME
        self.shoulder = home_frames[1, :3, 3]  # joint 2, the centre of the reach ball (on joint 1's axis: any HOME)
        centre_reach = float(jnp.linalg.norm(self.center - self.shoulder))
        if not centre_reach < cfg.task.reach_radius:
            bad.append(f"env.task.reach_radius={cfg.task.reach_radius}: must exceed the HOME ee's distance from the "
                       f"shoulder, {centre_reach:.3f} m (task 1's points lie in both balls)")
        if bad:
            raise ValueError("; ".join(bad))
        self.robot, self.cfg, self.ctrl_cfg, self.task = robot, cfg, ctrl_cfg, task
        self.reference = jaxlie.SO3.from_matrix(home_frames[-1, :3, :3])  # theta_ee = theta_tar = 0 here
        self.offsets = jnp.asarray(tasks.surface_offsets(cfg.task.box_half_size, cfg.task.n_o))
        base_geom = mujoco.mj_name2id(robot.mj, mujoco.mjtObj.mjOBJ_GEOM, "base_box")
        self.base_half = float(robot.mj.geom_size[base_geom].max())
        self.self_mask = jnp.asarray(self_collision_mask(cfg.n_l))
        self.twist_scale = jnp.asarray([cfg.max_linear_twist] * 3 + [cfg.max_angular_twist] * 3, jnp.float32)
        self.shield = None  # task 2 with cfg.shield: action_filter(self), a function (state, action) -> action
        if cfg.shield and task == 2:
            if action_filter is None:
                raise ValueError("env.shield=True: the env needs the action filter that carries it out "
                                 "(compose.make_env passes planner.shield)")
            self.shield = action_filter(self)

    @property
    def obs_o_size(self) -> int:
        return obs_o_size(self.cfg)

    def _write_mocap(self, d: mjx.Data, t: tasks.TaskState) -> mjx.Data:
        i_c, i_d = self.robot.idx.capture_mocap, self.robot.idx.debris_mocap
        return d.replace(mocap_pos=d.mocap_pos.at[i_c].set(t.capture_pos).at[i_d].set(t.debris_pos),
                         mocap_quat=d.mocap_quat.at[i_c].set(t.capture_quat).at[i_d].set(t.debris_quat))

    def observe(self, d: mjx.Data, t: tasks.TaskState):
        """Eqs. (30)-(33): s_c, s_o and the geometry the rewards need (p_ee, link points, surface points)."""
        idx = self.robot.idx
        frames = K.forward_kinematics(self.robot, d.qpos)
        twist = K.site_jacobian(self.robot, d) @ d.qvel
        p_ee = frames[-1, :3, 3]
        capture_rot = jaxlie.SO3(t.capture_quat) if self.cfg.observe_capture_orientation else jaxlie.SO3.identity()
        obs_c = jnp.concatenate([d.qpos[idx.arm_qpos], d.qvel[idx.arm_qvel], p_ee, twist[:3],
                                 euler(self.reference.inverse() @ jaxlie.SO3.from_matrix(frames[-1, :3, :3])),
                                 twist[3:], t.capture_pos, t.capture_vel,
                                 euler(self.reference.inverse() @ capture_rot), jnp.zeros(3)])
        link_pts = link_points(frames[:, :3, 3], self.cfg.n_l)
        surf_pts = tasks.surface_points(t.debris_pos, t.debris_quat, self.offsets)
        obs_o = jnp.concatenate([t.debris_pos, link_pts.reshape(-1), surf_pts.reshape(-1)])
        return obs_c, obs_o, (p_ee, link_pts, surf_pts)

    def start_scene(self, key: jax.Array) -> tuple[jnp.ndarray, tasks.TaskState]:
        """A fresh episode's geometry (Section V): qpos with the arm near the dexterous HOME, and the task state."""
        k_phi, k_task = jax.random.split(key)
        p = self.cfg.start_perturbation
        phi = self.home + jax.random.uniform(k_phi, (7,), minval=-p, maxval=p)
        qpos = self.data0.qpos.at[self.robot.idx.arm_qpos].set(phi)
        if self.task == 1:
            return qpos, tasks.init_task1(k_task, self.cfg.task, self.center, self.shoulder)
        frames = K.forward_kinematics(self.robot, qpos)
        return qpos, tasks.init_task2(k_task, self.cfg.task, frames[-1, :3, 3], frames[1, :3, 3],
                                      link_points(frames[:, :3, 3], self.cfg.n_l), self.base_half, self.center)

    def _start(self, key: jax.Array):
        """A fresh episode: data, controller state, task state and observations."""
        qpos, t = self.start_scene(key)
        d = K.position_stage(self.robot, self._write_mocap(self.data0.replace(qpos=qpos), t))  # (all a start reads)
        obs_c, obs_o, _ = self.observe(d, t)
        return d, C.init_state(self.robot, d), t, obs_c, obs_o

    def reset(self, key: jax.Array) -> State:
        """Start an episode (Section V: arm near the dexterous HOME, capture point within the workspace)."""
        with jax.default_matmul_precision(self.cfg.physics_precision):
            return self._reset(key)

    def step(self, state: State, action: jnp.ndarray) -> State:
        """One agent step: eq. (29) target, controller substeps, eqs. (30)-(38), termination, auto-reset."""
        with jax.default_matmul_precision(self.cfg.physics_precision):
            return self._restart(*self._advance(state, action))

    def step_batch(self, states: State, actions: jnp.ndarray) -> State:
        """`step` of a batch (leading axis of `states` and `actions`), the same states, with the auto-reset built
        for the finished envs only (`_restart_finished`)."""
        with jax.default_matmul_precision(self.cfg.physics_precision):
            return self._restart_finished(*jax.vmap(self._advance)(states, actions))

    def step_batch_to_end(self, states: State, actions: jnp.ndarray) -> State:
        """`step_batch` without the auto-reset, for a rollout that records each env's first episode only: an env
        whose episode ended steps on from where it ended, and no reset is traced into the program."""
        with jax.default_matmul_precision(self.cfg.physics_precision):
            return jax.vmap(self._advance)(states, actions)[0]

    def _fresh(self, key: jax.Array) -> dict:
        """The State fields that a new episode sets; the others describe the step that ended the last one."""
        d, ctrl, t, obs_c, obs_o = self._start(key)
        zero = jnp.zeros(())
        return {"data": d, "ctrl": ctrl, "task": t, "obs_c": obs_c, "obs_o": obs_o, "return_c": zero,
                "return_o": zero, "episode_length": jnp.zeros((), jnp.int32), "success": jnp.array(False)}

    def _reset(self, key: jax.Array) -> State:
        key, k_start = jax.random.split(key)
        fresh = self._fresh(k_start)
        zero, false, count = jnp.zeros(()), jnp.array(False), jnp.zeros((), jnp.int32)
        obs_c, d = fresh["obs_c"], fresh["data"]
        return State(**fresh, rewards={k: zero for k in ("r_c1", "r_c2", "r_c3", "r_o1", "r_o2")}, reward_c=zero,
                     reward_o=zero, terminated=false, truncated=false, final_obs_c=obs_c, final_obs_o=fresh["obs_o"],
                     final={"return_c": zero, "return_o": zero, "length": count, "success": false},
                     steps=count, key=key,
                     metrics={"distance": jnp.linalg.norm(obs_c[14:17] - obs_c[26:29]),
                              "manipulability": K.manipulability(self.robot, d), "field_active": false,
                              "obstacle_distance": zero,
                              "self_distance": zero, "self_collision": false, "nan": false,
                              "nan_resets": count})

    def _restart(self, state: State, key: jax.Array) -> State:
        """`state` with a fresh episode from `key` where its last step ended the episode."""
        done = state.terminated | state.truncated
        return with_fresh(state, self._fresh(key), lambda old, new: jnp.where(done, new, old))

    def _restart_finished(self, states: State, keys: jax.Array) -> State:
        """`_restart` of a batch, building fresh episodes only for the envs that finished: in pools of
        ceil(batch / RESET_POOL_SHARE) envs, gathered from their keys and scattered back, one pool after another
        until none is left (none at all when no env finished)."""
        n = states.terminated.shape[0]
        pool = -(-n // RESET_POOL_SHARE)

        def next_pool(carry):
            s, waiting = carry
            (rows,) = jnp.nonzero(waiting, size=pool, fill_value=n)  # fill rows are out of range: dropped below
            fresh = jax.vmap(self._fresh)(keys[jnp.minimum(rows, n - 1)])
            s = with_fresh(s, fresh, lambda old, new: old.at[rows].set(new, mode="drop"))
            return s, waiting.at[rows].set(False, mode="drop")

        return jax.lax.while_loop(lambda carry: jnp.any(carry[1]), next_pool,
                                  (states, states.terminated | states.truncated))[0]

    def _advance(self, state: State, action: jnp.ndarray) -> tuple[State, jax.Array]:
        """`step` up to the auto-reset: the state after the step, and the key of the episode that would follow."""
        cfg, robot = self.cfg, self.robot
        key, k_walk, k_reset = jax.random.split(state.key, 3)
        if action.shape != (6,):
            raise ValueError(f"an env action has 6 entries (the ee twist), not shape {action.shape}")
        if self.shield is not None:
            action = self.shield(state, action)
        twist = jnp.clip(action, -1.0, 1.0) * self.twist_scale
        g_ee = jaxlie.SE3.from_matrix(K.forward_kinematics(robot, state.data.qpos)[-1])
        g_target = C.target_pose(g_ee, twist, cfg.control_period)
        t = state.task
        d, ctrl, info = C.control_period(robot, self.ctrl_cfg, state.ctrl, state.data, g_target, twist, self.substeps)
        if self.task == 1:
            t = tasks.advance_task1(k_walk, cfg.task, t, self.center, self.shoulder, cfg.control_period)
        d = self._write_mocap(d, t)
        obs_c, obs_o, (p_ee, link_pts, surf_pts) = self.observe(d, t)
        lam = jnp.min(info["manipulability"])
        terms = reward_terms(cfg, p_ee, t.capture_pos, lam, link_pts, surf_pts, obstacle=self.task == 2)

        finite = (jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel)) & jnp.all(jnp.isfinite(obs_c))
                  & jnp.all(jnp.isfinite(obs_o)) & jnp.isfinite(lam))
        dist = jnp.linalg.norm(p_ee - t.capture_pos)
        obstacle_dist = jnp.min(pairwise_distances(link_pts, surf_pts))
        self_dist = jnp.min(jnp.where(self.self_mask, pairwise_distances(link_pts, link_pts), jnp.inf))
        terminated, captured, self_collision = episode_end(cfg, self.task, finite, dist, obstacle_dist, self_dist)
        success = state.success | captured

        terms = {k: jnp.where(finite, v, 0.0) for k, v in terms.items()}
        r_c, r_o = terms["r_c1"] + terms["r_c2"] + terms["r_c3"], terms["r_o1"] + terms["r_o2"]
        obs_c, obs_o = jnp.where(finite, obs_c, state.obs_c), jnp.where(finite, obs_o, state.obs_o)
        length = state.episode_length + 1
        truncated = ~terminated & (length >= cfg.episode_steps)
        ret_c, ret_o = state.return_c + r_c, state.return_o + r_o

        after = State(data=d, ctrl=ctrl, task=t, obs_c=obs_c, obs_o=obs_o, rewards=terms, reward_c=r_c,
                      reward_o=r_o, terminated=terminated, truncated=truncated, final_obs_c=obs_c, final_obs_o=obs_o,
                      return_c=ret_c, return_o=ret_o, episode_length=length, success=success,
                      final={"return_c": ret_c, "return_o": ret_o, "length": length, "success": success},
                      steps=state.steps + 1, key=key,
                      metrics={"distance": jnp.where(finite, dist, 0.0),
                               "manipulability": jnp.where(finite, lam, 0.0),
                               "field_active": finite & jnp.any(info["field_active"]),
                               "obstacle_distance": jnp.where(finite, obstacle_dist, 0.0),
                               "self_distance": jnp.where(finite, self_dist, 0.0), "self_collision": self_collision,
                               "nan": ~finite, "nan_resets": state.metrics["nan_resets"] + (~finite).astype(jnp.int32)})
        return after, k_reset


def make_env(robot: Robot, env_cfg: EnvConfig, ctrl_cfg: C.ControllerConfig, task: int, action_filter=None) -> Env:
    """The environment of eqs. (29)-(38) for task 1 or 2 of Section V; raises ValueError listing every
    invalid field. `action_filter` (not in the paper): a function of the env that returns the filter every task-2
    action passes through where `env_cfg.shield` is on (`planner.shield`; `compose.make_env` wires it in)."""
    return Env(robot, env_cfg, ctrl_cfg, task, action_filter)
