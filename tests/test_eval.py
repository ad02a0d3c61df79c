"""eval.py's video and scenarios without a training run: frames of hand-made states rendered with MuJoCo's C API
(the capture point and the debris box must show), MP4 and PNG-strip output, the one-line error where no renderer
can be made, and what each evaluation scenario changes in the configs, the loaded model and the sampled tasks."""

import mjx_debris  # noqa: F401  (sets the XLA CPU flag before JAX starts)

import dataclasses
import os
import pathlib
import subprocess
import sys

import imageio.v2 as imageio
import jax
import jax.numpy as jnp
import jaxlie
import mujoco
import numpy as np
import pytest
from conftest import ROOT

from mjx_debris import env as env_lib, eval_cli, evaluate, model, tasks, video
from mjx_debris.config import PRESETS, Config



def home_data(robot) -> mujoco.MjData:
    d = mujoco.MjData(robot.mj)
    d.qpos[robot.idx.arm_qpos] = env_lib.HOME
    mujoco.mj_kinematics(robot.mj, d)
    return d


def states(robot, n: int, in_view: bool = True):
    """n states of the arm turning at joint 1, with the capture point and the debris box beside the ee (or parked
    out of view): qpos (n, nq), mocap_pos (n, 2, 3), mocap_quat (n, 2, 4)."""
    d = home_data(robot)
    ee = d.site_xpos[robot.idx.ee_site]
    qpos = np.repeat(d.qpos[None], n, axis=0)
    qpos[:, robot.idx.arm_qpos.start] = np.linspace(0.0, 0.6, n)
    mocap_pos = np.repeat(d.mocap_pos[None], n, axis=0)
    mocap_pos[:, robot.idx.capture_mocap] = ee + [0.0, -0.3, 0.25] if in_view else tasks.PARKED
    mocap_pos[:, robot.idx.debris_mocap] = ee + [0.1, 0.35, 0.3] if in_view else tasks.PARKED
    return qpos, mocap_pos, np.repeat(d.mocap_quat[None], n, axis=0)


def colour_pixels(image: np.ndarray, channel: int) -> int:
    """Pixels in which `channel` (1 green: the capture sphere, 2 blue: the debris box) clearly dominates."""
    rgb = image.astype(int)
    others = np.delete(rgb, channel, axis=-1)
    return int(((rgb[..., channel] > 90) & (rgb[..., channel] > others.max(axis=-1) + 50)).sum())


def render_outputs(out: pathlib.Path) -> None:
    """What the render tests check, made in a fresh process (`rendered`), where MUJOCO_GL is set before mujoco is
    imported: frames.npy (one frame with the capture point and box in view, one with both parked), episode.mp4
    (6 states) and, with the encoder hidden, the PNG strip strip.png of 20 states."""
    robot = model.load()
    shown, hidden = states(robot, 1), states(robot, 1, in_view=False)
    np.save(out / "frames.npy", np.stack(list(video.frames(robot, *(np.concatenate(x) for x in zip(shown, hidden))))))
    video.render(out / "episode.mp4", robot, *states(robot, 6), fps=10.0)
    os.environ["IMAGEIO_FFMPEG_EXE"] = str(out / "no-ffmpeg")
    video.render(out / "strip.mp4", robot, *states(robot, 20), fps=10.0)


NO_RENDERER = 3  # exit status of the render process where no renderer can be created
CHILD = f"""
import pathlib, sys
sys.path.insert(0, {str(ROOT / "tests")!r})
import test_eval
try:
    test_eval.video.check_renderer()
except test_eval.video.NoRenderer as e:
    print(e, file=sys.stderr)
    sys.exit({NO_RENDERER})
test_eval.render_outputs(pathlib.Path(sys.argv[1]))
"""


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """The folder render_outputs wrote; skips where this machine can create no OpenGL context for MuJoCo."""
    out = tmp_path_factory.mktemp("render")
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    r = subprocess.run([sys.executable, "-c", CHILD, str(out)], capture_output=True, text=True, env=env, timeout=300)
    if r.returncode == NO_RENDERER:
        pytest.skip(f"no renderer on this machine: {r.stderr.strip()}")
    assert r.returncode == 0, r.stderr[-3000:]
    return out


def test_frames_show_the_capture_point_and_the_debris_box(rendered):
    shown, hidden = np.load(rendered / "frames.npy")
    assert shown.shape == (480, 640, 3) and shown.std() > 10
    assert colour_pixels(shown, 1) > 50 and colour_pixels(shown, 2) > 500
    assert colour_pixels(hidden, 1) == 0 and colour_pixels(hidden, 2) == 0  # the colours come from those bodies


def test_mp4_holds_every_frame(rendered):
    path = rendered / "episode.mp4"
    assert path.is_file() and path.stat().st_size > 0, "no MP4: imageio-ffmpeg (a dependency) brings ffmpeg"
    decoded = imageio.mimread(path)
    assert len(decoded) == 6
    assert colour_pixels(decoded[0], 1) > 20 and colour_pixels(decoded[0], 2) > 200
    assert np.abs(decoded[0].astype(int) - decoded[-1].astype(int)).max() > 50  # the arm moved


def test_without_an_encoder_a_png_strip_is_written(rendered):
    assert not (rendered / "strip.mp4").exists()
    strip = imageio.imread(rendered / "strip.png")
    assert strip.shape[:2] == (480, 640 * video.STRIP_FRAMES)
    assert strip.std() > 10 and colour_pixels(strip[:, :640], 1) > 50


def test_strip_indices_keep_the_first_and_last_frame():
    assert video.strip_indices(100).tolist() == [0, 14, 28, 42, 57, 71, 85, 99]
    assert video.strip_indices(3).tolist() == [0, 1, 2]


def run_eval(*args, **env):
    environ = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    return subprocess.run([sys.executable, str(ROOT / "eval.py"), *args], cwd=ROOT, capture_output=True, text=True,
                          env={**environ, "JAX_PLATFORMS": "cpu", **env}, timeout=300)


@pytest.mark.parametrize("backend, message", [("glfw", "no OpenGL renderer with MUJOCO_GL='glfw'"),
                                              ("not-a-backend", "cannot be imported with MUJOCO_GL='not-a-backend'")])
def test_no_renderer_is_one_line_before_the_evaluation(tmp_path, backend, message):
    """glfw without a screen cannot make a context; an unknown MUJOCO_GL breaks mujoco's import."""
    r = run_eval(str(tmp_path / "missing_run"), "--video", str(tmp_path / "v.mp4"), MUJOCO_GL=backend)
    assert r.returncode == 2, r.stderr[-2000:]
    assert message in r.stderr and "MUJOCO_GL=egl" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not list(tmp_path.iterdir())  # failed before looking for the run, wrote nothing


def test_episode_poses_cut_each_episode_at_its_end():
    steps, envs, nq = 5, 3, 2
    active = np.array([[1, 1, 1], [1, 1, 1], [1, 0, 1], [0, 0, 1], [0, 0, 1]], bool)  # ends after 3, 2, 5 steps
    qpos = np.arange(steps * envs * nq, dtype=float).reshape(steps, envs, nq)
    rec = {"active": active, "qpos": qpos, "mocap_pos": np.zeros((steps, envs, 2, 3)),
           "mocap_quat": np.zeros((steps, envs, 2, 4))}
    q, mp, mq = evaluate.episode_poses(rec, 2)
    np.testing.assert_array_equal(q, np.concatenate([qpos[:3, 0], qpos[:2, 1]]))
    assert mp.shape == (5, 2, 3) and mq.shape == (5, 2, 4)


def test_distances_leave_out_the_episode_that_ended_in_a_nan_reset():
    steps, envs = 3, 3
    active = np.ones((steps, envs), bool)
    done = np.zeros((steps, envs), bool)
    done[-1] = True
    nan = np.zeros((steps, envs), bool)
    nan[-1, 1] = True  # env 1 diverges: its distance grows, then its physics turns NaN and the env is reset
    distance = np.array([[0.3, 0.3, 0.5], [0.2, 40.0, 0.4], [0.1, 6000.0, 0.3]])
    flags = np.zeros((steps, envs), bool)
    rec = {"active": active, "done": done, "nan": nan, "distance": distance, "captured": distance <= 0.05,
           "success": flags, "collision": flags, "self_collision": flags, "field_active": flags,
           "manipulability": np.ones((steps, envs)), "return_c": np.zeros((steps, envs)),
           "return_o": np.zeros((steps, envs)), "length": np.full((steps, envs), steps)}
    s = evaluate.summarize(rec, 0.1, 2)
    assert s["nan_resets"] == 1
    assert s["mean_final_distance"] == pytest.approx((0.1 + 0.3) / 2)
    assert s["mean_distance"] == pytest.approx((0.3 + 0.2 + 0.1 + 0.5 + 0.4 + 0.3) / 6)
    rec["nan"][:] = True
    assert evaluate.summarize(rec, 0.1, 2)["mean_distance"] is None


def test_more_video_episodes_than_episodes_fail_before_loading(tmp_path):
    with pytest.raises(evaluate.EvalError, match="--video-episodes 3: must be between 1 and --episodes 2"):
        evaluate.evaluate(tmp_path / "missing_run", 2, None, 0, "train", video=tmp_path / "v.mp4", video_episodes=3)


def test_negative_noise_fails_before_loading(tmp_path):
    with pytest.raises(evaluate.EvalError, match="--noise -1.0: must be >= 0"):
        evaluate.evaluate(tmp_path / "missing_run", 2, None, 0, "train", noise=-1.0)


def test_shielded_and_noisy_reports_do_not_overwrite_the_plain_one(tmp_path):
    names = {evaluate.report_path(tmp_path, {"scenario": "far_targets", "shield": shield, "noise": noise}).name
             for shield in (False, True) for noise in (0.0, 0.1)}
    assert names == {"eval_far_targets.json", "eval_far_targets_shield.json", "eval_far_targets_noise0.1.json",
                     "eval_far_targets_shield_noise0.1.json"}


def changed_fields(a, b, prefix="") -> set[str]:
    """Dotted names of the leaf fields in which two (nested) config dataclasses differ."""
    out = set()
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x):
            out |= changed_fields(x, y, f"{prefix}{f.name}.")
        elif x != y:
            out.add(prefix + f.name)
    return out


def test_each_scenario_changes_only_what_it_names():
    cfg = Config()
    expected = {"train": set(), "far_targets": {"env.task.workspace_radius", "env.task.capture_distance"},
                "light_base": {"model.base_mass"}, "heavy_base": {"model.base_mass"},
                "steep_obstacle": {"env.task.face_angle"}}
    assert set(expected) == set(evaluate.SCENARIOS)
    for scenario, fields in expected.items():
        assert changed_fields(cfg, evaluate.scenario_config(cfg, scenario)) == fields, scenario
    with pytest.raises(evaluate.EvalError, match="unknown"):
        evaluate.scenario_config(cfg, "moon_base")


@pytest.mark.parametrize("scenario, factor", [("light_base", 0.5), ("heavy_base", 2.0)])
def test_base_mass_scenarios_scale_the_loaded_base(robot, scenario, factor):
    changed = model.load(evaluate.scenario_config(Config(), scenario).model).mj
    base = robot.idx.base_body
    np.testing.assert_allclose(changed.body_mass[base], factor * robot.mj.body_mass[base])
    np.testing.assert_allclose(changed.body_inertia[base], factor * robot.mj.body_inertia[base], rtol=1e-6)
    others = np.arange(robot.mj.nbody) != base
    np.testing.assert_array_equal(changed.body_mass[others], robot.mj.body_mass[others])


def task2_placements(robot, task_cfg, n: int = 128):
    """n task-2 resets from HOME (tasks.init_task2, vmapped without jit: no compile) and the start ee."""
    d = home_data(robot)
    ee, shoulder = d.site_xpos[robot.idx.ee_site].copy(), d.xpos[robot.idx.link_bodies[1]].copy()
    link_pts = env_lib.link_points(jnp.asarray(np.vstack([d.xpos[list(robot.idx.link_bodies)], ee])), 3)
    base_half = float(robot.mj.geom("base_box").size.max())
    sample = jax.vmap(lambda k: tasks.init_task2(k, task_cfg, jnp.asarray(ee, jnp.float32),
                                                 jnp.asarray(shoulder, jnp.float32), link_pts, base_half,
                                                 jnp.asarray(ee, jnp.float32)))
    return jax.device_get(sample(jax.random.split(jax.random.PRNGKey(0), n))), ee


def test_far_targets_draw_capture_points_beyond_the_trained_range(robot):
    train_cfg, far_cfg = (evaluate.scenario_config(PRESETS["behind"], s).env.task for s in ("train", "far_targets"))
    centre = home_data(robot).site_xpos[robot.idx.ee_site]
    shoulder = home_data(robot).xpos[robot.idx.link_bodies[1]]
    walk = {}
    for name, cfg in (("train", train_cfg), ("far", far_cfg)):
        t = jax.vmap(lambda k, c=cfg: tasks.init_task1(k, c, jnp.asarray(centre, jnp.float32),
                                                      jnp.asarray(shoulder, jnp.float32)))(
            jax.random.split(jax.random.PRNGKey(1), 256))
        walk[name] = np.linalg.norm(np.asarray(t.capture_pos) - centre, axis=1)
    assert walk["train"].max() <= 0.2 + 1e-6 and 0.2 < walk["far"].max() <= 0.3 + 1e-6  # task 1: ball radius x1.5
    (train, ee), (far, _) = task2_placements(robot, train_cfg), task2_placements(robot, far_cfg)
    assert train.blocked.mean() > 0.95 and far.blocked.mean() > 0.95
    d_train = np.linalg.norm(train.capture_pos[train.blocked] - ee, axis=1)
    d_far = np.linalg.norm(far.capture_pos[far.blocked] - ee, axis=1)
    assert 0.4 - 1e-4 <= d_train.min() and d_train.max() <= 0.55 + 1e-4
    assert 0.55 - 1e-4 <= d_far.min() and d_far.max() <= 0.70 + 1e-4


def face_angles(t, ee) -> np.ndarray:
    """Angle between the box face normal (the box's x axis) and the direction from the capture point to the ee."""
    normal = np.asarray(jax.vmap(lambda q: jaxlie.SO3(q).as_matrix()[:, 0])(t.debris_quat))
    back = ee - t.capture_pos
    back /= np.linalg.norm(back, axis=1, keepdims=True)
    return np.arccos(np.clip((normal * back).sum(axis=1), -1.0, 1.0))


def test_steep_obstacle_turns_the_box_further_across_the_path(robot):
    train_cfg, steep_cfg = (evaluate.scenario_config(PRESETS["behind"], s).env.task
                            for s in ("train", "steep_obstacle"))
    (train, ee), (steep, _) = task2_placements(robot, train_cfg), task2_placements(robot, steep_cfg)
    assert train.blocked.mean() > 0.95 and steep.blocked.mean() > 0.95
    beta_train, beta_steep = face_angles(train, ee)[train.blocked], face_angles(steep, ee)[steep.blocked]
    assert 2.0 - 1e-3 <= beta_train.min() and beta_train.max() <= 2.8 + 1e-3
    assert 2.8 - 1e-3 <= beta_steep.min() and beta_steep.max() <= 3.1 + 1e-3


def test_eval_command_line_is_one_parser_with_one_line_errors(capsys):
    """eval.py's flags through tyro like train.py's: its scenarios are evaluate's, a bad value is one line."""
    from typing import get_args
    assert get_args(eval_cli.Scenario) == evaluate.SCENARIOS
    for args, message in ((["runs/none", "--scenario", "moon"], "invalid choice 'moon' for argument '--scenario'"),
                          (["runs/none", "--episodes", "many"], "Error parsing --episodes"),
                          ([], "Missing from eval.py: RUN_DIR")):
        assert eval_cli.main(args) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err and len(err.strip().splitlines()) == 1, err
