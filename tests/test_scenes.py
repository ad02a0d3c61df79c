"""Task 2's scene families on fixed env resets: the default (partial) family obscures the straight path partly and
lies where task 1 trained the frozen capture critic; the behind family still generates valid, fully blocked scenes."""

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
import pytest

from mjx_debris import config, scenes, tasks
from mjx_debris import env as env_lib


def box_distance_numpy(x, pos, rot, half):
    """Distance of points x (n, 3) to a solid box (0 inside), in NumPy: the closest point of the box, clamped."""
    local = (x - pos) @ rot
    closest = np.clip(local, -half, half)
    return np.linalg.norm(local - closest, axis=1)


def test_segment_box_distance_matches_a_dense_numpy_search():
    """The sampled segment distance against 20,001 points per segment and the clamped closest point (an independent
    formula), for random boxes and segments; within the 33 samples' spacing."""
    rng = np.random.default_rng(0)
    half = np.array([0.15, 0.25, 0.1])
    for _ in range(50):
        pos = rng.uniform(-0.3, 0.3, 3)
        quat = np.asarray(jaxlie.SO3.sample_uniform(jax.random.PRNGKey(int(rng.integers(1 << 30)))).wxyz)
        a, b = rng.uniform(-0.6, 0.6, 3), rng.uniform(-0.6, 0.6, 3)
        t = np.linspace(0.0, 1.0, 20001)[:, None]
        dense = box_distance_numpy(a + t * (b - a), pos, np.asarray(jaxlie.SO3(jnp.asarray(quat)).as_matrix()),
                                   half).min()
        sampled = float(tasks.segment_box_distance(jnp.asarray(a), jnp.asarray(b), jnp.asarray(pos),
                                                   jnp.asarray(quat), tuple(half)))
        spacing = np.linalg.norm(b - a) / 32
        assert max(sampled, 0.0) == pytest.approx(dense, abs=spacing / 2 + 1e-5), (sampled, dense)


@pytest.fixture(scope="module")
def figures(robot):
    """scenes.obstruction and scenes.support of 256 task-2 and 2,048 task-1 resets of the paper and behind presets."""
    out = {}
    for preset in ("paper", "behind"):
        cfg = config.PRESETS[preset]
        env1, env2 = (env_lib.make_env(robot, cfg.env, cfg.controller, t) for t in (1, 2))
        task1, task2 = scenes.resets(env1, jax.random.PRNGKey(1), 2048), scenes.resets(env2, jax.random.PRNGKey(2), 256)
        out[preset] = scenes.obstruction(env2, task2) | scenes.support(task1, task2)
    return out


def test_partial_scenes_obscure_the_path_partly_where_task_1_trained(figures):
    f = figures["paper"]
    assert config.PRESETS["paper"].env.task.family == "partial"
    assert f["valid"] >= 0.98, f
    assert f["within_near"] >= 0.9 and 0.1 <= f["through"] <= 0.4, f  # most pass within 5 cm, some through, not all
    assert f["points_near_task1"] >= 0.95 and f["start_distances_inside"] >= 0.9, f


def test_behind_scenes_stay_valid_and_fully_blocked(figures):
    f = figures["behind"]
    assert f["valid"] >= 0.98 and f["through"] == 1.0 and f["start_in_front_of_face"] == 0.0, f
    assert f["points_near_task1"] < 0.05, f  # why the frozen Q_c extrapolated there
