"""TD3 with capture and obstacle critic pairs (paper eqs. (23)-(28), (39)-(41)) on tiny networks."""

import mjx_debris  # noqa: F401  (sets the XLA CPU flag before jax starts)

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_debris import env as E
from mjx_debris import td3

OBS_C, OBS_O, ACT, N = 38, 9, 6, 16
CFG = td3.TD3Config(actor_hidden=(16,), capture_hidden=(16,), obstacle_hidden=(16,), policy_delay=3)
STATIC = ("config", "train_capture", "use_obstacle")
update = jax.jit(td3.update, static_argnames=STATIC)
targets = jax.jit(td3.target_values, static_argnames=("config", "use_obstacle"))
act = jax.jit(td3.act, static_argnames="use_obstacle")
TASK1 = dict(config=CFG, train_capture=True, use_obstacle=False)
TASK2 = dict(config=CFG, train_capture=False, use_obstacle=True)


def make_batch(seed, obs_o_dim, n=N, discount=None):
    rng = np.random.default_rng(seed)
    f = lambda *shape: jnp.asarray(rng.normal(size=shape), jnp.float32)  # noqa: E731
    return td3.Transition(
        obs_c=f(n, OBS_C), obs_o=f(n, obs_o_dim), action=jnp.asarray(rng.uniform(-1, 1, (n, ACT)), jnp.float32),
        reward_c=f(n), reward_o=f(n), next_obs_c=f(n, OBS_C), next_obs_o=f(n, obs_o_dim),
        discount=jnp.asarray(rng.integers(0, 2, n) if discount is None else discount, jnp.float32),
    )


def leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(b), strict=True))


def _run(state, n_steps, obs_o_dim, flags, seed0):
    states, metrics = [state], []
    for i in range(n_steps):
        state, m = update(state, make_batch(seed0 + i, obs_o_dim), jax.random.PRNGKey(seed0 + i), **flags)
        states.append(state)
        metrics.append(m)
    return states, metrics


@pytest.fixture(scope="module")
def task1_run():
    """Task 1 (size-0 obs_o): states[0] fresh, states[i] after the i-th update."""
    return _run(td3.init(jax.random.PRNGKey(0), CFG, OBS_C, 0, ACT, use_obstacle=False), 7, 0, TASK1, 100)


@pytest.fixture(scope="module")
def task2_run(task1_run):
    start = td3.new_task2_state(jax.random.PRNGKey(1), task1_run[0][-1], CFG, OBS_C, OBS_O, ACT)
    return _run(start, 4, OBS_O, TASK2, 200)


def with_out_layer(params, kernel, bias):
    inner = dict(params["params"])
    inner["out"] = {"kernel": jnp.asarray(kernel, jnp.float32), "bias": jnp.asarray(bias, jnp.float32)}
    return {"params": inner}


def test_target_is_reward_plus_discounted_min_of_target_biases(task2_run):
    # Zero final kernels: Q'_k(s', a') = b_k whatever s', a'; y = r + gamma * discount * min_k b_k.
    state = task2_run[0][0]
    cap = state.capture.replace(target=with_out_layer(state.capture.target, np.zeros((2, 16, 1)), [[0.3], [-0.7]]))
    obs = state.obstacle.replace(target=with_out_layer(state.obstacle.target, np.zeros((2, 16, 1)), [[-0.2], [0.4]]))
    state = state.replace(capture=cap, obstacle=obs)
    batch = make_batch(7, OBS_O, discount=[0, 1] * (N // 2))
    batch = batch.replace(reward_o=-jnp.abs(batch.reward_o))  # r_o <= 0, as eqs. (37)-(38) make it
    y = targets(state, batch, jax.random.PRNGKey(0), config=CFG, use_obstacle=True)
    d = np.array([0, 1] * (N // 2))
    np.testing.assert_allclose(y["capture"], np.asarray(batch.reward_c) + 0.99 * d * -0.7, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(y["obstacle"], np.asarray(batch.reward_o) + 0.99 * d * -0.2, rtol=1e-6, atol=1e-6)
    # discount 0 rows: y = r exactly (terminal); discount 1 rows: r - 0.693
    np.testing.assert_array_equal(np.asarray(y["capture"])[::2], np.asarray(batch.reward_c)[::2])


def test_obstacle_target_stays_between_the_lowest_return_and_zero(task2_run):
    # Q'_ok = 3 and 5 everywhere, r_o = -1: y_o = -1 + 0.99 * 3 = 1.97 > 0 where s' continues, so capped at 0.
    state = task2_run[0][0]
    obs = state.obstacle.replace(target=with_out_layer(state.obstacle.target, np.zeros((2, 16, 1)), [[5.0], [3.0]]))
    batch = make_batch(7, OBS_O, discount=[0, 1] * (N // 2)).replace(reward_o=-jnp.ones(N))
    y = targets(state.replace(obstacle=obs), batch, jax.random.PRNGKey(0), config=CFG, use_obstacle=True)
    np.testing.assert_array_equal(y["obstacle"], np.array([-1.0, 0.0] * (N // 2), np.float32))
    # Q'_ok = -1e4: y_o = -1 - 9,900 where s' continues, below the lowest return of the default r_o, so floored.
    floor = E.obstacle_return_floor(E.EnvConfig(), CFG.gamma)  # -(1 / 0.01 + 10)
    obs = state.obstacle.replace(target=with_out_layer(state.obstacle.target, np.zeros((2, 16, 1)), [[-1e4], [-1e4]]))
    y = targets(state.replace(obstacle=obs), batch, jax.random.PRNGKey(0), config=CFG, use_obstacle=True,
                obstacle_floor=floor)
    np.testing.assert_allclose(y["obstacle"], np.array([-1.0, -110.0] * (N // 2), np.float32), rtol=1e-6)


@pytest.mark.parametrize("noise,expected", [(0.0, {-0.4}), (1e4, {0.1, -0.5})])
def test_target_policy_smoothing_clips_noise_and_action(task1_run, noise, expected):
    # mu'(s')_0 = tanh(atanh 0.9) = 0.9 (zero kernel); Q'_1 = 2 relu(a_0), Q'_2 = -relu(a_0) + 0.5.
    # No noise: a'_0 = 0.9 -> min(1.8, -0.4) = -0.4.
    # Huge noise clipped to +-0.5: a'_0 = clip(0.9 -+ 0.5, -1, 1) in {0.4, 1.0} -> min in {0.1, -0.5}.
    state = task1_run[0][0]
    a_bias = np.zeros(ACT)
    a_bias[0] = np.arctanh(0.9)
    actor = with_out_layer(state.actor_target, np.zeros((16, ACT)), a_bias)
    hidden = np.zeros((2, OBS_C + ACT, 16))
    hidden[:, OBS_C + 0, 0] = 1.0  # unit 0 = relu(a_0)
    out = np.zeros((2, 16, 1))
    out[0, 0, 0], out[1, 0, 0] = 2.0, -1.0
    critic = with_out_layer(state.capture.target, out, [[0.0], [0.5]])
    critic["params"]["hidden_0"] = {"kernel": jnp.asarray(hidden, jnp.float32), "bias": jnp.zeros((2, 16))}
    state = state.replace(actor_target=actor, capture=state.capture.replace(target=critic))
    batch = make_batch(8, 0, n=32, discount=np.ones(32))
    cfg = dataclasses.replace(CFG, target_noise=noise)
    q_next = (np.asarray(targets(state, batch, jax.random.PRNGKey(4), config=cfg, use_obstacle=False)["capture"])
              - np.asarray(batch.reward_c)) / 0.99
    assert {round(float(q), 4) for q in q_next} == expected


def test_actor_and_targets_update_exactly_every_policy_delay_steps(task1_run):
    states, metrics = task1_run
    for i in range(1, 8):
        prev, cur = states[i - 1], states[i]
        actor_step = i % 3 == 0
        assert same(prev.actor_params, cur.actor_params) != actor_step, i
        assert same(prev.actor_opt_state, cur.actor_opt_state) != actor_step, i
        assert same(prev.actor_target, cur.actor_target) != actor_step, i
        assert same(prev.capture.target, cur.capture.target) != actor_step, i
        assert not same(prev.capture.params, cur.capture.params), i  # critics learn every step
        assert same(prev.obstacle, cur.obstacle), i  # task 1 never touches the obstacle pair
        assert float(metrics[i - 1]["actor_updated"]) == float(actor_step)
        assert float(metrics[i - 1]["skipped"]) == 0.0
        assert int(cur.step) == i
    # eq. (28) with tau = 0.005 at step 3
    for t_new, t_old, online in zip(leaves(states[3].actor_target), leaves(states[2].actor_target),
                                    leaves(states[3].actor_params)):
        np.testing.assert_allclose(t_new, 0.005 * online + 0.995 * t_old, rtol=1e-6, atol=1e-7)


def test_task2_freezes_capture_critics_and_trains_the_rest(task1_run, task2_run):
    task1_final = task1_run[0][-1]
    states, metrics = task2_run
    assert int(states[0].step) == 0 and states[0].actor_params["params"]["hidden_0"]["kernel"].shape[0] == OBS_C + OBS_O
    for i in range(1, 5):
        prev, cur = states[i - 1], states[i]
        assert same(cur.capture, task1_final.capture)  # params, targets and Adam state, bit for bit
        assert not same(prev.obstacle.params, cur.obstacle.params)
        assert same(prev.obstacle.target, cur.obstacle.target) != (i == 3)
        assert same(prev.actor_params, cur.actor_params) != (i == 3)
        assert {"obstacle_critic_loss", "obstacle_q", "actor_objective"} <= metrics[i - 1].keys()
        assert all(np.isfinite(float(v)) for v in metrics[i - 1].values())


def test_task2_capture_critics_learn_when_asked(task1_run):
    """train_capture with use_obstacle (`update`'s flags are independent): the capture pair takes an Adam step on
    every call and a soft target step (eq. 28, tau = 0.005) with the actor, next to the obstacle pair."""
    start = td3.new_task2_state(jax.random.PRNGKey(1), task1_run[0][-1], CFG, OBS_C, OBS_O, ACT)
    states, _ = _run(start, 3, OBS_O, dict(TASK2, train_capture=True), 200)
    for i in range(1, 4):
        prev, cur = states[i - 1], states[i]
        assert not same(prev.capture.params, cur.capture.params)
        assert same(prev.capture.target, cur.capture.target) != (i == 3)
    for t_new, t_old, online in zip(leaves(states[3].capture.target), leaves(states[2].capture.target),
                                    leaves(states[3].capture.params)):
        np.testing.assert_allclose(t_new, 0.005 * online + 0.995 * t_old, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize(
    "flags,field,obs_o_dim", [(TASK1, "reward_c", 0), (TASK1, "obs_c", 0), (TASK2, "reward_o", OBS_O),
                              (TASK2, "next_obs_o", OBS_O)]
)
def test_non_finite_batch_skips_the_whole_update(task1_run, task2_run, flags, field, obs_o_dim):
    # start at step 2 so that the poisoned call (number 3) is an actor + target step
    state = (task1_run if flags is TASK1 else task2_run)[0][2]
    batch = make_batch(9, obs_o_dim)
    poisoned = getattr(batch, field).at[0].set(jnp.nan if field != "obs_c" else jnp.inf)
    new, m = update(state, batch.replace(**{field: poisoned}), jax.random.PRNGKey(9), **flags)
    assert float(m["skipped"]) == 1.0 and float(m["actor_updated"]) == 0.0
    assert int(new.step) == 3 and int(new.skipped_updates) == 1
    for part in ("actor_params", "actor_target", "actor_opt_state", "capture", "obstacle"):
        assert same(getattr(new, part), getattr(state, part)), part
    after, m2 = update(new, batch, jax.random.PRNGKey(9), **flags)  # a clean batch is used again
    assert float(m2["skipped"]) == 0.0 and int(after.skipped_updates) == 1 and int(after.step) == 4


def test_vmap_over_seeds_matches_each_seed_alone():
    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    init = lambda k: td3.init(k, CFG, OBS_C, 0, ACT, use_obstacle=False)  # noqa: E731
    step = jax.jit(jax.vmap(lambda s, b, k: td3.update(s, b, k, **TASK1)))
    batched = jax.vmap(init)(keys)
    singles = [init(k) for k in keys]
    for i in range(3):  # call 3 is an actor step: lax.cond under vmap
        batches = [make_batch(300 + 2 * i + s, 0) for s in range(2)]
        ks = jax.random.split(jax.random.PRNGKey(i), 2)
        batched, m = step(batched, jax.tree.map(lambda *x: jnp.stack(x), *batches), ks)
        singles = [update(singles[s], batches[s], ks[s], **TASK1)[0] for s in range(2)]
    np.testing.assert_array_equal(batched.step, [3, 3])
    np.testing.assert_array_equal(m["actor_updated"], [1.0, 1.0])
    for s in range(2):
        for b, u in zip(leaves(jax.tree.map(lambda x: x[s], batched)), leaves(singles[s]), strict=True):
            np.testing.assert_allclose(b, u, rtol=1e-5, atol=1e-6)
    assert not same(singles[0].actor_params, singles[1].actor_params)


def test_act_is_deterministic_without_noise_and_clipped_with_it(task1_run, task2_run):
    obs_c = jnp.asarray(np.random.default_rng(0).normal(size=(64, OBS_C)), jnp.float32)
    state = task1_run[0][-1]
    a0 = act(state, obs_c, jnp.zeros((64, 0)), jax.random.PRNGKey(0), 0.0, use_obstacle=False)
    a1 = act(state, obs_c, jnp.zeros((64, 0)), jax.random.PRNGKey(1), 0.0, use_obstacle=False)
    assert a0.shape == (64, ACT) and np.array_equal(a0, a1) and np.all(np.abs(a0) < 1)
    noisy = np.asarray(act(state, obs_c, jnp.zeros((64, 0)), jax.random.PRNGKey(1), 10.0, use_obstacle=False))
    assert np.all(np.abs(noisy) <= 1) and np.mean(np.abs(noisy) == 1) > 0.8
    obs_o = jnp.ones((64, OBS_O))
    assert act(task2_run[0][-1], obs_c, obs_o, jax.random.PRNGKey(0), 0.1, use_obstacle=True).shape == (64, ACT)


def test_new_task2_state_checks_dimensions(task1_run):
    with pytest.raises(ValueError, match="obs_o_dim=0"):
        td3.new_task2_state(jax.random.PRNGKey(0), task1_run[0][0], CFG, OBS_C, 0, ACT)
    with pytest.raises(ValueError, match="take 44 inputs"):
        td3.new_task2_state(jax.random.PRNGKey(0), task1_run[0][0], CFG, OBS_C + 1, OBS_O, ACT)


@pytest.mark.parametrize("sees_c", [False, True])
def test_obstacle_critics_see_s_c_only_when_asked(task1_run, sees_c):
    """TD3Config.obstacle_sees_capture_state: Q_o's input is concat(s_c, s_o), so its targets y_o move with s'_c;
    by default they do not (the target actor's last layer is zeroed, so a' does not move either). Either way a
    task-2 update trains the obstacle pair."""
    cfg = dataclasses.replace(CFG, obstacle_sees_capture_state=sees_c)
    start = td3.new_task2_state(jax.random.PRNGKey(1), task1_run[0][-1], cfg, OBS_C, OBS_O, ACT)
    start = start.replace(actor_target=with_out_layer(start.actor_target, np.zeros((16, ACT)), np.full(ACT, 0.3)))
    kernel = start.obstacle.params["params"]["hidden_0"]["kernel"]
    assert kernel.shape[-2] == (OBS_C if sees_c else 0) + OBS_O + ACT
    batch = make_batch(3, OBS_O, discount=np.ones(N))
    moved = batch.replace(next_obs_c=batch.next_obs_c + 1.0)
    y = lambda b: np.asarray(targets(start, b, jax.random.PRNGKey(0), config=cfg, use_obstacle=True)["obstacle"])
    assert np.abs(y(moved) - y(batch)).max() > 1e-4 if sees_c else np.array_equal(y(moved), y(batch))
    after, metrics = update(start, batch, jax.random.PRNGKey(0), config=cfg, train_capture=False, use_obstacle=True)
    assert float(metrics["skipped"]) == 0 and not same(after.obstacle.params, start.obstacle.params)


@pytest.mark.parametrize(
    "field,value,line",
    [
        ("gamma", 1.0, "td3.gamma=1.0: must be in [0, 1)"),
        ("gamma", -0.1, "td3.gamma=-0.1: must be in [0, 1)"),
        ("tau", 0.0, "td3.tau=0.0: must be in (0, 1]"),
        ("tau", 1.5, "td3.tau=1.5: must be in (0, 1]"),
        ("actor_lr", 0.0, "td3.actor_lr=0.0: must be > 0"),
        ("critic_lr", -1e-3, "td3.critic_lr=-0.001: must be > 0"),
        ("policy_delay", 0, "td3.policy_delay=0: must be an integer >= 1"),
        ("target_noise", -0.2, "td3.target_noise=-0.2: must be >= 0"),
        ("target_noise_clip", -0.5, "td3.target_noise_clip=-0.5: must be >= 0"),
        ("exploration_noise", float("nan"), "td3.exploration_noise=nan: must be >= 0"),
        ("actor_hidden", (800, 0), "td3.actor_hidden=(800, 0): must be a tuple of positive integers"),
        ("capture_hidden", (-4,), "td3.capture_hidden=(-4,): must be a tuple of positive integers"),
        ("obstacle_hidden", [600], "td3.obstacle_hidden=[600]: must be a tuple of positive integers"),
        ("max_grad_norm", 0.0, "td3.max_grad_norm=0.0: must be None or > 0"),
        ("imitation_weight", -0.5, "td3.imitation_weight=-0.5: must be >= 0"),
        ("imitate_planner", True, "td3.imitate_planner=True: needs td3.imitation_weight > 0"),
        ("saturation_penalty", -1.0, "td3.saturation_penalty=-1.0: must be >= 0"),
    ],
)
def test_config_problems_single_fields(field, value, line):
    assert td3.TD3Config(**{field: value}).problems() == [line]


def test_config_problems_alphas():
    assert td3.TD3Config().problems() == [] and td3.TD3Config(max_grad_norm=1.0).problems() == []
    assert td3.TD3Config(alpha_c=0.3, alpha_o=0.7).problems() == []
    # the paper's "alpha > 1" cannot sum to 1: both must lie in (0, 1)
    assert td3.TD3Config(alpha_c=1.5, alpha_o=-0.5).problems() == [
        "td3.alpha_c=1.5: must be in (0, 1)",
        "td3.alpha_o=-0.5: must be in (0, 1)",
    ]
    assert td3.TD3Config(alpha_c=0.0, alpha_o=1.0).problems() == [
        "td3.alpha_c=0.0: must be in (0, 1)",
        "td3.alpha_o=1.0: must be in (0, 1)",
    ]
    assert td3.TD3Config(alpha_c=0.6, alpha_o=0.6).problems() == [
        "td3.alpha_c+alpha_o=1.2: must equal 1 (tolerance 1e-6)"
    ]
    with pytest.raises(ValueError, match=r"td3.gamma=1.0"):
        td3.init(jax.random.PRNGKey(0), td3.TD3Config(gamma=1.0), OBS_C, 0, ACT, use_obstacle=False)


def test_static_actor_phase_matches_the_step_counter(task1_run, task2_run):
    """update_actor=False, False, True (the training loop's block for policy_delay 3) gives the states of the
    lax.cond path in both tasks, up to float32 rounding (XLA fuses the soft update differently: 1 ulp seen)."""
    static = jax.jit(td3.update, static_argnames=STATIC + ("update_actor",))
    for (states, _), obs_o_dim, flags, seed0 in ((task1_run, 0, TASK1, 100), (task2_run, OBS_O, TASK2, 200)):
        state = states[0]
        for i in range(3):
            state, m = static(state, make_batch(seed0 + i, obs_o_dim), jax.random.PRNGKey(seed0 + i), **flags,
                              update_actor=i == 2)
            assert ("actor_objective" in m) == (i == 2)
        for a, b in zip(leaves(state), leaves(states[3]), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_imitation_pulls_the_actor_to_the_marked_actions_only(task1_run):
    """td3.imitation_weight: actor steps on one minibatch bring mu(s) to the stored actions of the rows marked
    imitate and leave the unmarked rows' distance alone; with no row marked the step is the paper's eq. (41), up to
    float32 rounding (the term adds 0 * gradient, which XLA fuses differently)."""
    cfg = dataclasses.replace(CFG, imitation_weight=10.0, actor_lr=1e-2, policy_delay=1)
    flags = dict(config=cfg, train_capture=False, use_obstacle=True, update_actor=True)
    step = jax.jit(td3.update, static_argnames=tuple(flags))
    start = td3.new_task2_state(jax.random.PRNGKey(1), task1_run[0][-1], cfg, OBS_C, OBS_O, ACT)
    batch, key = make_batch(5, OBS_O), jax.random.PRNGKey(5)
    marked = jnp.arange(N) < N // 2

    def gaps(state):
        mu = act(state, batch.obs_c, batch.obs_o, key, 0.0, use_obstacle=True)
        return np.asarray(jnp.sum((mu - batch.action) ** 2, axis=-1))

    state = start
    for _ in range(200):
        state, _ = step(state, batch, key, imitate=marked, **flags)
    before, after = gaps(start), gaps(state)
    assert after[:N // 2].mean() < 0.1 * before[:N // 2].mean()
    assert after[N // 2:].mean() > 0.5 * before[N // 2:].mean()

    plain = dict(flags, config=dataclasses.replace(cfg, imitation_weight=0.0))
    none_marked, _ = step(start, batch, key, imitate=jnp.zeros(N, bool), **flags)
    for a, b in zip(leaves(none_marked), leaves(step(start, batch, key, **plain)[0]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)

    # td3.imitate_planner: with planner labels in the batch, mu(s) goes to the label, not to the executed action
    labels = jnp.asarray(np.random.default_rng(6).uniform(-1, 1, (N, ACT)), jnp.float32)
    labelled, state = batch.replace(expert_action=labels), start
    for _ in range(200):
        state, _ = step(state, labelled, key, imitate=jnp.ones(N, bool), **flags)
    mu = act(state, batch.obs_c, batch.obs_o, key, 0.0, use_obstacle=True)
    to_label = np.asarray(jnp.sum((mu - labels) ** 2, axis=-1))
    to_action = np.asarray(jnp.sum((mu - batch.action) ** 2, axis=-1))
    assert to_label.mean() < 0.1 * before.mean() and to_action.mean() > 0.5 * before.mean()


def test_saturation_penalty_moves_only_saturated_outputs_toward_the_edge(task1_run):
    """td3.saturation_penalty: with a constant critic Q = 0.3 (zero final kernels: no critic gradient) and an actor
    whose pre-tanh output is its bias z (zero final kernel), J = 0.3 - lambda * mean(max(|z| - 2, 0)^2), worked by
    hand, and one actor step moves the biases beyond |z| = 2 toward 0 and leaves the others; without the penalty it
    moves none (a fresh state: Adam's moments at 0)."""
    state = task1_run[0][0]
    z = np.array([5.0, -5.0, 3.0, 0.0, 1.0, -2.5], np.float32)
    capture = state.capture.replace(params=with_out_layer(state.capture.params, np.zeros((2, 16, 1)), [[0.3], [0.3]]))
    state = state.replace(actor_params=with_out_layer(state.actor_params, np.zeros((16, ACT)), z), capture=capture)
    batch, key = make_batch(9, 0), jax.random.PRNGKey(9)

    def step(weight):
        flags = dict(config=dataclasses.replace(CFG, saturation_penalty=weight), train_capture=False,
                     use_obstacle=False, update_actor=True)
        return jax.jit(td3.update, static_argnames=tuple(flags))(state, batch, key, **flags)

    after, metrics = step(2.0)
    # excess (3, 3, 1, 0, 0, 0.5): mean of squares 19.25 / 6; the critic term is the bias 0.3
    np.testing.assert_allclose(metrics["actor_objective"], 0.3 - 2.0 * 19.25 / 6, rtol=1e-6)
    moved = np.asarray(after.actor_params["params"]["out"]["bias"]) - z
    assert np.all(moved[[0, 2]] < 0) and np.all(moved[[1, 5]] > 0) and np.all(moved[[3, 4]] == 0)
    unpenalized, metrics = step(0.0)
    np.testing.assert_allclose(metrics["actor_objective"], 0.3, rtol=1e-6)
    assert same(unpenalized.actor_params, state.actor_params)
