"""Functional TD3 with a capture critic pair and an obstacle critic pair (paper Section III, eqs. (23)-(28);
Section IV.C, eqs. (39)-(41)).

Everything is a pure function over pytrees: `init`, `new_task2_state`, `update` and `act` can be jit-compiled
(pass `config` and the bool flags as static arguments) and vmapped over seeds.

Curriculum (docs/training.md):
  task 1: `init(..., use_obstacle=False)`, `update(..., train_capture=True, use_obstacle=False)`;
          the actor is mu(s_c) and maximizes mean(min_k Q_ck), eqs. (25)-(26).
  task 2: `new_task2_state(...)`, `update(..., train_capture=False, use_obstacle=True)`;
          a fresh actor mu(s_c, s_o) maximizes eq. (41); the capture critics are frozen (no gradient step,
          no target update) and a fresh obstacle pair learns from r_o.

Observations: `Transition.obs_o` is always present. In task 1 it has size 0 (shape (..., 0)), so a task-1
replay buffer spends no memory on it; the obstacle pair of a task-1 state then sees only the action and is
never trained or read (it is replaced by `new_task2_state`).

Network shapes live in the state as static fields (`actor_net`, `capture_net`, `obstacle_net`), so `act`
and `update` need no architecture arguments; the config's hidden sizes are read only when a state is built.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjx_debris.networks import Actor, Critic, apply_twin, init_twin


SATURATION_EDGE = 2.0  # |z| where tanh(z) = 0.96 and its slope has fallen to 0.07: `TD3Config.saturation_penalty`


@dataclasses.dataclass(frozen=True)
class TD3Config:
    """TD3 hyperparameters. The paper gives only network sizes; the rest follow Fujimoto et al. (2018)."""

    gamma: float = 0.99  # reward discount of eqs. (24), (40)
    tau: float = 0.005  # target smoothing factor of eqs. (27)-(28)
    actor_lr: float = 1e-3  # Adam step size for theta (Fujimoto et al. 2018 use 1e-3 for both nets)
    critic_lr: float = 1e-3  # Adam step size for phi_ck, phi_ok
    policy_delay: int = 2  # actor and target updates every policy_delay critic updates
    target_noise: float = 0.2  # std of eps_2, the target policy smoothing noise of eq. (24)
    target_noise_clip: float = 0.5  # eps_2 is clipped to [-c, c]
    exploration_noise: float = 0.1  # std of eps_1, the noise_scale the training loop passes to `act`
    alpha_c: float = 0.5  # weight of the capture critics in eq. (41); alpha_c + alpha_o = 1
    alpha_o: float = 0.5  # weight of the obstacle critics in eq. (41)
    actor_hidden: tuple[int, ...] = (800, 800)  # the actor's hidden layers (Section V)
    capture_hidden: tuple[int, ...] = (400, 400)  # each capture critic's hidden layers (Section V)
    obstacle_hidden: tuple[int, ...] = (600, 600)  # each obstacle critic's hidden layers (Section V)
    max_grad_norm: float | None = None  # per-network global-norm gradient clipping; None: no clipping
    # not in the paper: weight lambda of a saturation penalty, lambda * mean(max(|z| - SATURATION_EDGE, 0)^2) over the
    # actor's pre-tanh outputs z, subtracted from the actor objective: zero on unsaturated actions, it restores the
    # gradient that tanh's flat tails take away from a saturated actor (without it 3 of 8 task-1 seeds stalled with
    # half their action entries at the bound; with it none, RESULTS.md "Seeds that stall"); 0: no penalty
    saturation_penalty: float = 1.0
    # the obstacle critics see concat(s_c, s_o) (joint angles and velocities, ee pose and twist) instead of s_o
    obstacle_sees_capture_state: bool = False
    # not in the paper: weight beta of a behaviour-cloning term in the task-2 actor objective, eq. (41) minus
    # beta * mean|Q| * mean ||mu(s) - a||^2 over the minibatch rows from B_p whose episode ended in a capture
    # (self-imitation; mean|Q| of eq. (41)'s critic term, not differentiated, as in TD3+BC); 0: eq. (41) alone
    imitation_weight: float = 0.0
    # with imitation_weight: clone the planner's action stored with every task-2 transition (`planner.detour` at
    # the stored state, noise-free; DAgger-style labels of the actor's own states, Ross et al. 2011) on all rows
    # of the minibatch, instead of the stored actions of captured episodes
    imitate_planner: bool = False

    def problems(self) -> list[str]:
        """One line per invalid field (field, value, rule)."""
        out = []
        if not 0.0 <= self.gamma < 1.0:
            out.append(f"td3.gamma={self.gamma}: must be in [0, 1)")
        if not 0.0 < self.tau <= 1.0:
            out.append(f"td3.tau={self.tau}: must be in (0, 1]")
        for name in ("actor_lr", "critic_lr"):
            value = getattr(self, name)
            if not value > 0:
                out.append(f"td3.{name}={value}: must be > 0")
        if not (isinstance(self.policy_delay, int) and self.policy_delay >= 1):
            out.append(f"td3.policy_delay={self.policy_delay}: must be an integer >= 1")
        for name in ("target_noise", "target_noise_clip", "exploration_noise"):
            value = getattr(self, name)
            if not value >= 0:
                out.append(f"td3.{name}={value}: must be >= 0")
        for name in ("alpha_c", "alpha_o"):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                out.append(f"td3.{name}={value}: must be in (0, 1)")
        if not abs(self.alpha_c + self.alpha_o - 1.0) <= 1e-6:
            out.append(f"td3.alpha_c+alpha_o={self.alpha_c + self.alpha_o}: must equal 1 (tolerance 1e-6)")
        for name in ("actor_hidden", "capture_hidden", "obstacle_hidden"):
            value = getattr(self, name)
            if not (isinstance(value, tuple) and all(isinstance(h, int) and h > 0 for h in value)):
                out.append(f"td3.{name}={value}: must be a tuple of positive integers")
        if not self.imitation_weight >= 0:
            out.append(f"td3.imitation_weight={self.imitation_weight}: must be >= 0")
        if self.imitate_planner and not self.imitation_weight > 0:
            out.append("td3.imitate_planner=True: needs td3.imitation_weight > 0")
        if not self.saturation_penalty >= 0:
            out.append(f"td3.saturation_penalty={self.saturation_penalty}: must be >= 0")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0:
            out.append(f"td3.max_grad_norm={self.max_grad_norm}: must be None or > 0")
        return out


@struct.dataclass
class Transition:
    """One experience tuple (s, a, r, s') of Section III with both reward channels (Section IV.B-C).

    discount is 0 when the episode terminated at s' (eq. (24): y = r) and 1 otherwise; on time-limit
    truncation it stays 1 and next_obs_* hold the true final observation (not the auto-reset one).
    """

    obs_c: jnp.ndarray  # (..., 38) s_c of eq. (30)
    obs_o: jnp.ndarray  # (..., n_o_dim) s_o of eq. (31); size 0 in task 1
    action: jnp.ndarray  # (..., 6) end-effector body twist, in [-1, 1]
    reward_c: jnp.ndarray  # (...,) capture reward
    reward_o: jnp.ndarray  # (...,) obstacle reward
    next_obs_c: jnp.ndarray
    next_obs_o: jnp.ndarray
    discount: jnp.ndarray  # (...,) 0 if terminated else 1
    expert_action: jnp.ndarray | None = None  # (..., 6) the planner's action at s (`TD3Config.imitate_planner`)


@struct.dataclass
class CriticPair:
    """A twin critic pair: online params phi_k, target params phi'_k (leading axis 2) and their Adam state."""

    params: Any
    target: Any
    opt_state: Any


@struct.dataclass
class TD3State:
    """Actor theta, theta', two critic pairs, optimizer states and counters (Sections III and IV.C)."""

    actor_params: Any
    actor_target: Any
    actor_opt_state: Any
    capture: CriticPair
    obstacle: CriticPair
    step: jnp.ndarray  # int32: number of `update` calls, skipped ones included
    skipped_updates: jnp.ndarray  # int32: updates discarded by the non-finite guard
    actor_net: Actor = struct.field(pytree_node=False)
    capture_net: Critic = struct.field(pytree_node=False)
    obstacle_net: Critic = struct.field(pytree_node=False)


def _check(config: TD3Config) -> None:
    bad = config.problems()
    if bad:
        raise ValueError("invalid TD3 config:\n  " + "\n  ".join(bad))


def _optimizer(lr: float, max_grad_norm: float | None) -> optax.GradientTransformation:
    adam = optax.adam(lr)
    return adam if max_grad_norm is None else optax.chain(optax.clip_by_global_norm(max_grad_norm), adam)


def _actor_input(obs_c: jnp.ndarray, obs_o: jnp.ndarray, use_obstacle: bool) -> jnp.ndarray:
    return jnp.concatenate([obs_c, obs_o], axis=-1) if use_obstacle else obs_c


def obstacle_input(config: TD3Config, obs_c: jnp.ndarray, obs_o: jnp.ndarray) -> jnp.ndarray:
    """What Q_ok of eqs. (39)-(41) see: s_o, or concat(s_c, s_o) with config.obstacle_sees_capture_state."""
    return jnp.concatenate([obs_c, obs_o], axis=-1) if config.obstacle_sees_capture_state else obs_o


def _init_actor(key: jax.Array, config: TD3Config, in_dim: int, action_dim: int):
    net = Actor(config.actor_hidden, action_dim)
    params = net.init(key, jnp.zeros((1, in_dim)))
    return net, params, _optimizer(config.actor_lr, config.max_grad_norm).init(params)


def _init_pair(key: jax.Array, config: TD3Config, hidden: tuple[int, ...], obs_dim: int, action_dim: int):
    net = Critic(hidden)
    params = init_twin(net, key, jnp.zeros((1, obs_dim)), jnp.zeros((1, action_dim)))
    # One optimizer state per critic (vmap over the pair axis): gradient clipping stays per network.
    opt_state = jax.vmap(_optimizer(config.critic_lr, config.max_grad_norm).init)(params)
    return net, CriticPair(params=params, target=params, opt_state=opt_state)


def _check_dims(obs_c_dim: int, obs_o_dim: int, action_dim: int) -> None:
    for name, value, low in (("obs_c_dim", obs_c_dim, 1), ("obs_o_dim", obs_o_dim, 0), ("action_dim", action_dim, 1)):
        if not (isinstance(value, int) and value >= low):
            raise ValueError(f"{name}={value}: must be an integer >= {low}")


def init(
    key: jax.Array, config: TD3Config, obs_c_dim: int, obs_o_dim: int, action_dim: int, use_obstacle: bool
) -> TD3State:
    """Fresh theta = theta', phi_k = phi'_k for both pairs (Section III; eqs. (23)-(28), (39)-(41)).

    The actor sees concat(s_c, s_o) when use_obstacle (mu(s_c, s_o) of Section V.B), else s_c.
    """
    _check(config)
    _check_dims(obs_c_dim, obs_o_dim, action_dim)
    k_actor, k_capture, k_obstacle = jax.random.split(key, 3)
    actor_in = obs_c_dim + (obs_o_dim if use_obstacle else 0)
    actor_net, actor_params, actor_opt = _init_actor(k_actor, config, actor_in, action_dim)
    capture_net, capture = _init_pair(k_capture, config, config.capture_hidden, obs_c_dim, action_dim)
    obstacle_dim = obs_o_dim + (obs_c_dim if config.obstacle_sees_capture_state else 0)
    obstacle_net, obstacle = _init_pair(k_obstacle, config, config.obstacle_hidden, obstacle_dim, action_dim)
    return TD3State(
        actor_params=actor_params,
        actor_target=actor_params,
        actor_opt_state=actor_opt,
        capture=capture,
        obstacle=obstacle,
        step=jnp.zeros((), jnp.int32),
        skipped_updates=jnp.zeros((), jnp.int32),
        actor_net=actor_net,
        capture_net=capture_net,
        obstacle_net=obstacle_net,
    )


def new_task2_state(
    key: jax.Array, task1_state: TD3State, config: TD3Config, obs_c_dim: int, obs_o_dim: int, action_dim: int
) -> TD3State:
    """Task-2 start (Section V.B): new actor mu(s_c, s_o) and Adam state, the task-1 capture pair (online and
    target, to stay frozen under eq. (41)), a fresh obstacle pair for eqs. (39)-(40); counters restart at 0."""
    _check(config)
    _check_dims(obs_c_dim, obs_o_dim, action_dim)
    if obs_o_dim == 0:
        raise ValueError("obs_o_dim=0: task 2 needs the obstacle state s_o")
    first = task1_state.capture.params["params"]["hidden_0" if task1_state.capture_net.hidden else "out"]
    if first["kernel"].shape[-2] != obs_c_dim + action_dim:
        raise ValueError(
            f"task-1 capture critics take {first['kernel'].shape[-2]} inputs, "
            f"not obs_c_dim + action_dim = {obs_c_dim + action_dim}"
        )
    fresh = init(key, config, obs_c_dim, obs_o_dim, action_dim, use_obstacle=True)
    return fresh.replace(capture=task1_state.capture, capture_net=task1_state.capture_net)


def target_values(
    state: TD3State, batch: Transition, key: jax.Array, config: TD3Config, *, use_obstacle: bool,
    obstacle_floor: float = -jnp.inf,
) -> dict[str, jnp.ndarray]:
    """Eqs. (24) and (40): y = r + gamma * discount * min_k Q'_k(s', clip(mu'(s') + clip(eps_2, -c, c), -1, 1)).

    Returns {"capture": y_c} and, when use_obstacle, "obstacle": y_o (same a' for both pairs). y_o is kept in
    [obstacle_floor, 0], the bounds that r_o puts on Q_o (r_o <= 0; `env.obstacle_return_floor`): without
    the cap at 0 the obstacle pair diverged to positive values at one update per collected transition, without the
    floor to -8,683 where returns end near -200 (benchmarks/RESULTS.md, "Task 2 on a CPU analog").
    """
    eps = config.target_noise * jax.random.normal(key, batch.action.shape, batch.action.dtype)
    eps = jnp.clip(eps, -config.target_noise_clip, config.target_noise_clip)
    mu_next = state.actor_net.apply(state.actor_target, _actor_input(batch.next_obs_c, batch.next_obs_o, use_obstacle))
    next_action = jnp.clip(mu_next + eps, -1.0, 1.0)

    def bellman(net, target_params, next_obs, reward):
        q_next = apply_twin(net, target_params, next_obs, next_action).min(axis=0)
        return reward + config.gamma * batch.discount * q_next

    y = {"capture": bellman(state.capture_net, state.capture.target, batch.next_obs_c, batch.reward_c)}
    if use_obstacle:
        y["obstacle"] = jnp.clip(bellman(state.obstacle_net, state.obstacle.target,
                                         obstacle_input(config, batch.next_obs_c, batch.next_obs_o),
                                         batch.reward_o), obstacle_floor, 0.0)
    return y


def _all_finite(tree) -> jnp.ndarray:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


def _critic_step(net, pair: CriticPair, obs, action, y, opt, train: bool):
    """Eqs. (23)/(39): L_k = mean_i (y_i - Q_k(s_i, a_i))^2, one Adam step per critic when train."""

    def loss_fn(params):
        q = apply_twin(net, params, obs, action)
        losses = jnp.mean((y - q) ** 2, axis=-1)
        return losses.sum(), (losses.mean(), q.mean())

    if not train:
        _, (loss, q_mean) = loss_fn(pair.params)
        return pair, loss, q_mean, jnp.isfinite(loss)
    (_, (loss, q_mean)), grads = jax.value_and_grad(loss_fn, has_aux=True)(pair.params)
    updates, opt_state = jax.vmap(opt.update)(grads, pair.opt_state, pair.params)
    params = optax.apply_updates(pair.params, updates)
    finite = jnp.isfinite(loss) & _all_finite(grads)
    return pair.replace(params=params, opt_state=opt_state), loss, q_mean, finite


def _soft(do: jnp.ndarray, tau: float, target, online):
    """Eqs. (27)-(28): target <- tau * online + (1 - tau) * target where do, else unchanged."""
    return jax.tree.map(lambda t, o: jnp.where(do, tau * o + (1.0 - tau) * t, t), target, online)


def critic_steps(state: TD3State, batch: Transition, y: dict, config: TD3Config, *, train_capture: bool,
                 use_obstacle: bool):
    """Eqs. (23)/(39): one Adam step of each trained critic towards its targets y; the capture pair's loss and mean
    Q also where it is frozen. Returns (capture, obstacle, metrics, finite)."""
    opt = _optimizer(config.critic_lr, config.max_grad_norm)
    capture, c_loss, c_q, finite = _critic_step(
        state.capture_net, state.capture, batch.obs_c, batch.action, y["capture"], opt, train_capture
    )
    metrics = {"capture_critic_loss": c_loss, "capture_q": c_q}
    obstacle = state.obstacle
    if use_obstacle:
        obstacle, o_loss, o_q, o_finite = _critic_step(
            state.obstacle_net, state.obstacle, obstacle_input(config, batch.obs_c, batch.obs_o), batch.action,
            y["obstacle"], opt, True
        )
        finite = finite & o_finite
        metrics.update(obstacle_critic_loss=o_loss, obstacle_q=o_q)
    return capture, obstacle, metrics, finite


def actor_objective(state: TD3State, capture: CriticPair, obstacle: CriticPair, batch: Transition,
                    config: TD3Config, *, use_obstacle: bool, imitate: jnp.ndarray | None):
    """J(theta) of eq. (41), alpha_c min_k Q_ck + alpha_o min_k Q_ok averaged over the minibatch (eq. (26),
    mean min_k Q_ck, without the obstacle pair), minus the imitation and saturation terms where the config has
    them: a function of the actor's parameters."""
    actor_obs = _actor_input(batch.obs_c, batch.obs_o, use_obstacle)
    obstacle_obs = obstacle_input(config, batch.obs_c, batch.obs_o)

    def critic_value(action):
        q_c = apply_twin(state.capture_net, capture.params, batch.obs_c, action).min(axis=0)
        if not use_obstacle:
            return jnp.mean(q_c)
        q_o = apply_twin(state.obstacle_net, obstacle.params, obstacle_obs, action).min(axis=0)
        q = config.alpha_c * q_c + config.alpha_o * q_o
        if not (config.imitation_weight and imitate is not None):
            return jnp.mean(q)
        target = batch.action if batch.expert_action is None else batch.expert_action
        gap = jnp.sum((action - target) ** 2, axis=-1)
        cloning = jnp.sum(jnp.where(imitate, gap, 0.0)) / jnp.maximum(jnp.sum(imitate), 1)
        return jnp.mean(q) - config.imitation_weight * jax.lax.stop_gradient(jnp.mean(jnp.abs(q))) * cloning

    def objective(actor_params):
        if not config.saturation_penalty:
            return critic_value(state.actor_net.apply(actor_params, actor_obs))
        z = state.actor_net.apply(actor_params, actor_obs, pre_tanh=True)
        excess = jnp.maximum(jnp.abs(z) - SATURATION_EDGE, 0.0)
        return critic_value(jnp.tanh(z)) - config.saturation_penalty * jnp.mean(excess ** 2)

    return objective


def actor_step(state: TD3State, objective, config: TD3Config, update_actor: bool | None):
    """Gradient ascent on the objective, one Adam step, on the policy_delay-th updates (by the step counter, or as
    the static update_actor says). Returns (params, opt_state, objective before the step or None, did it,
    finite)."""
    opt = _optimizer(config.actor_lr, config.max_grad_norm)

    def step(_):
        j, grads = jax.value_and_grad(objective)(state.actor_params)
        ascent = jax.tree.map(jnp.negative, grads)
        updates, opt_state = opt.update(ascent, state.actor_opt_state, state.actor_params)
        params = optax.apply_updates(state.actor_params, updates)
        return params, opt_state, j, _all_finite(grads) & jnp.isfinite(j)

    def hold(_):
        j = objective(state.actor_params)
        return state.actor_params, state.actor_opt_state, j, jnp.isfinite(j)

    if update_actor is None:
        do_actor = (state.step + 1) % config.policy_delay == 0
        params, opt_state, j, finite = jax.lax.cond(do_actor, step, hold, None)
        return params, opt_state, j, do_actor, finite
    if update_actor:
        params, opt_state, j, finite = step(None)
        return params, opt_state, j, jnp.array(True), finite
    return state.actor_params, state.actor_opt_state, None, jnp.array(False), jnp.array(True)


def update(
    state: TD3State,
    batch: Transition,
    key: jax.Array,
    config: TD3Config,
    *,
    train_capture: bool,
    use_obstacle: bool,
    update_actor: bool | None = None,
    obstacle_floor: float = -jnp.inf,
    imitate: jnp.ndarray | None = None,
) -> tuple[TD3State, dict[str, jnp.ndarray]]:
    """One TD3 gradient step: critics by eqs. (23)-(24) / (39)-(40); every policy_delay-th call the actor by
    eq. (41) (eqs. (25)-(26) without the obstacle pair) and soft targets by eqs. (27)-(28).

    Static flags: train_capture steps the capture pair (task 1); use_obstacle feeds s_o to the actor and
    trains the obstacle pair on r_o (task 2), its targets kept above obstacle_floor (`target_values`). An
    untrained pair is bit-identical afterwards, targets included.
    The actor and targets update on calls number policy_delay, 2 * policy_delay, ... (1-based), decided by
    `lax.cond` on the step counter; a caller that knows the phase passes update_actor=True/False instead
    (static: under vmap a cond would run both branches). If any loss, objective or gradient is non-finite,
    the whole step is discarded: only step and skipped_updates advance. imitate, (batch,) bool, marks the rows
    whose actions the task-2 actor also imitates with config.imitation_weight (`replay.sample_mixed`): their
    batch.expert_action where the batch holds one, else batch.action.

    Metrics (float32 scalars): capture_critic_loss and capture_q (for a frozen pair: its TD loss and mean Q
    under the current policy's targets), obstacle_critic_loss and obstacle_q (when use_obstacle),
    actor_objective (J of eq. (41) / (26), with the imitation and saturation terms if any, before this step's
    actor update; absent when update_actor=False),
    actor_updated, skipped.
    """
    y = target_values(state, batch, key, config, use_obstacle=use_obstacle, obstacle_floor=obstacle_floor)
    capture, obstacle, metrics, finite = critic_steps(state, batch, y, config, train_capture=train_capture,
                                                      use_obstacle=use_obstacle)
    objective = actor_objective(state, capture, obstacle, batch, config, use_obstacle=use_obstacle, imitate=imitate)
    actor_params, actor_opt_state, j, do_actor, a_finite = actor_step(state, objective, config, update_actor)
    if j is not None:
        metrics["actor_objective"] = j
    finite = finite & a_finite

    if train_capture:
        capture = capture.replace(target=_soft(do_actor, config.tau, capture.target, capture.params))
    if use_obstacle:
        obstacle = obstacle.replace(target=_soft(do_actor, config.tau, obstacle.target, obstacle.params))
    candidate = state.replace(
        actor_params=actor_params,
        actor_target=_soft(do_actor, config.tau, state.actor_target, actor_params),
        actor_opt_state=actor_opt_state,
        capture=capture,
        obstacle=obstacle,
    )
    kept = jax.tree.map(lambda new, old: jnp.where(finite, new, old), candidate, state)  # a non-finite step: none
    skipped = jnp.logical_not(finite)
    new_state = kept.replace(
        step=state.step + 1, skipped_updates=state.skipped_updates + skipped.astype(jnp.int32)
    )
    metrics.update(
        actor_updated=(do_actor & finite).astype(jnp.float32),
        skipped=skipped.astype(jnp.float32),
    )
    return new_state, {k: jnp.asarray(v, jnp.float32) for k, v in metrics.items()}


def act(
    state: TD3State,
    obs_c: jnp.ndarray,
    obs_o: jnp.ndarray,
    key: jax.Array,
    noise_scale: float | jnp.ndarray,
    use_obstacle: bool,
) -> jnp.ndarray:
    """a(t) = clip(mu(s) + eps_1, -1, 1), eps_1 ~ N(0, noise_scale^2) (Section III); mu(s) itself at noise_scale 0.

    use_obstacle (static) must match the actor: s = concat(s_c, s_o) in task 2, s_c in task 1.
    """
    action = state.actor_net.apply(state.actor_params, _actor_input(obs_c, obs_o, use_obstacle))
    return jnp.clip(action + noise_scale * jax.random.normal(key, action.shape, action.dtype), -1.0, 1.0)
