"""train.py and eval.py end to end on a tiny run: outputs, checkpoints, SIGKILL + --resume reproducing an
uninterrupted run step for step, --resume of a finished run, Ctrl-C, and eval.py's report and errors. Runs share JAX's
compilation cache."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT

TINY = ["--preset", "smoke", "--model.integrator", "euler", "--train.seeds", "1", "--train.num-envs", "4", "--env.episode-steps", "5",
        "--replay.capacity-per-env", "20", "--train.task1-episodes", "16", "--train.task2-episodes", "12",
        "--train.checkpoint-every", "1", "--train.steps-per-epoch", "5", "--train.updates-per-epoch", "2",
        "--train.batch-size", "16", "--train.warmup-epochs", "1", "--train.final-eval-episodes", "4"]
TASK1_EPOCHS = 4  # ceil(16 episodes * 5 steps / (5 steps per epoch * 4 envs))
EPOCHS = TASK1_EPOCHS + 3  # + ceil(12 * 5 / (5 * 4))


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory):
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(tmp_path_factory.mktemp("jax_cache")),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", JAX_PLATFORMS="cpu")
    return env


def run(script, *args, env, clone=ROOT, cwd=ROOT, **kw):
    return subprocess.run([sys.executable, str(clone / script), *args], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=900, **kw)


@pytest.fixture(scope="module")
def second_clone(tmp_path_factory):
    """train.py, eval.py, the package and its models copied to another folder, as another clone of the repo: its
    scripts import the package beside them (sys.path[0]), so a run folder made by this one must work there too."""
    clone = tmp_path_factory.mktemp("clone2")
    for name in ("train.py", "eval.py"):
        shutil.copy(ROOT / name, clone / name)
    for name in ("mjx_debris", "models"):
        shutil.copytree(ROOT / name, clone / name, ignore=shutil.ignore_patterns("__pycache__"))
    return clone


def moved(run_dir, to):
    """The run folder moved elsewhere (its original stays for the other tests); nothing in it names the clone."""
    shutil.copytree(run_dir, to)
    written = [p.read_text() for p in (to / "config.json", *to.glob("checkpoints/*/meta/metadata"))]
    assert written and all(str(ROOT) not in text for text in written)
    return to


def metric_lines(out):
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in h.items() if k not in ("seconds", "wall_seconds")} for h in lines]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, cache_env):
    out = tmp_path_factory.mktemp("runs") / "a"
    r = run("train.py", *TINY, "--out", str(out), env=cache_env)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, r


def test_run_writes_every_output(finished_run):
    out, r = finished_run
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["checkpoint"] == EPOCHS
    assert [len(summary[f"task{t}_solved"]["seeds"]) for t in (1, 2)] == [1, 1]  # one seed, solved or None
    for name in ("config.json", "metrics.csv", "summary.json", "task1_capture_reward.png",
                 "task2_capture_reward.png", "task2_success.png"):
        assert (out / name).is_file(), name
    final = json.loads((out / "eval_train.json").read_text())  # eval.py's report of the last checkpoint
    assert final["step"] == EPOCHS and final["noise"] == 0.0 and final["overall"]["episodes"] == 4
    assert summary["final_eval"] == {"success_rate": final["overall"]["success_rate"], "episodes": 4,
                                     "collision_rate": final["overall"]["collision_rate"], "report": "eval_train.json"}
    assert len(metric_lines(out)) == EPOCHS
    assert any((out / "tensorboard").iterdir())
    assert "task 2 epoch" in r.stdout and "steps/s" in r.stdout
    assert (out / run_marker()).is_file()
    progress = [line for line in r.stdout.splitlines() if " epoch " in line and "steps/s" in line]
    assert progress and all("elapsed, ETA" in line and "nan" not in line for line in progress), progress


def run_marker():
    from mjx_debris.run_folder import MARKER
    return MARKER


def test_sigterm_while_compiling_stops_within_seconds(tmp_path, cache_env):
    """Nothing is owed while the programs compile (an empty compilation cache here): SIGTERM stops the run within
    seconds, not after the compile; the folder it leaves holds no checkpoint, so --resume says to start it again
    and a new run takes the folder without --force."""
    from mjx_debris import run_folder

    out = tmp_path / "t"
    env = cache_env | {"JAX_COMPILATION_CACHE_DIR": str(tmp_path / "empty_cache")}
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *TINY, "--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = [proc.stdout.readline()]
    while lines[-1] and "compiling" not in lines[-1]:  # (a line with the compile's start, or the end of stdout)
        lines.append(proc.stdout.readline())
    if "compiling" not in lines[-1]:
        proc.kill()
        pytest.fail("no compile line: " + "".join(lines) + proc.stderr.read()[-2000:])
    time.sleep(1.0)
    sent = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert time.perf_counter() - sent < 10, stdout
    assert proc.returncode == 0, stderr[-3000:]
    assert "SIGTERM while compiling: stopped" in stdout and '"interrupted": true' in stdout
    assert (out / run_marker()).is_file() and not run_folder.has_checkpoint(out)
    r = run("train.py", *TINY, "--out", str(out), "--resume", env=cache_env)
    assert r.returncode == 2 and "stopped before its first checkpoint" in r.stderr, r.stderr[-2000:]
    run_folder.prepare_output(out, resume=False, force=False)  # what a new run does first: no --force needed


def test_load_policy_acts_like_the_saved_actor(finished_run):
    """The Python API: a run's task-2 policy is mu(concat(s_c, s_o)) of the saved actor (a NumPy forward pass of
    its parameters: ReLU layers, tanh out), for one observation and for a batch; bad input is one clear error."""
    import mjx_debris
    from mjx_debris import env as env_lib, evaluate

    policy = mjx_debris.load_policy(finished_run[0])
    assert (policy.task, policy.step) == (2, EPOCHS)
    rng = np.random.default_rng(0)
    obs_c = rng.normal(size=(5, env_lib.OBS_C_SIZE)).astype(np.float32)
    obs_o = rng.normal(size=(5, policy.obs_o_size)).astype(np.float32)
    layers = policy.agent.actor_params["params"]
    x = np.concatenate([obs_c, obs_o], axis=-1).astype(np.float64)
    for i in range(len(layers) - 1):
        x = np.maximum(x @ np.asarray(layers[f"hidden_{i}"]["kernel"]) + np.asarray(layers[f"hidden_{i}"]["bias"]), 0)
    expected = np.tanh(x @ np.asarray(layers["out"]["kernel"]) + np.asarray(layers["out"]["bias"]))
    batch = policy(obs_c, obs_o)
    assert batch.shape == (5, 6)
    np.testing.assert_allclose(batch, expected, atol=1e-5)
    np.testing.assert_allclose(policy(obs_c[2], obs_o[2]), batch[2], atol=1e-6)
    with pytest.raises(ValueError, match="also takes obs_o"):
        policy(obs_c)
    with pytest.raises(ValueError, match="last axis must be"):
        policy(obs_c[:, :5], obs_o)
    with pytest.raises(evaluate.EvalError, match="seed 3: the run trained seeds 0..0"):
        mjx_debris.load_policy(finished_run[0], seed=3)
    with pytest.raises(evaluate.EvalError, match="--episodes 0: must be an integer >= 1"):
        evaluate.evaluate(finished_run[0], episodes=0)


def test_metrics_csv_keeps_one_column_per_field_across_tasks(tmp_path):
    """Task-2 epochs bring the obstacle critic's fields: metrics.csv gains their columns (task-1 rows empty there),
    and a Logger made from that history, as a resume in task 2 makes it, writes the same file."""
    from mjx_debris.progress import Logger

    task1 = {"episodes": [1, 2], "return_c": [-1.0, -2.0], "task": 1, "epoch": 1, "env_steps": 10}
    history = [task1, task1 | {"task": 2, "epoch": 2, "obstacle_q": [0.5, 0.25]},
               task1 | {"task": 2, "epoch": 3, "obstacle_q": [0.75, 1.0]}]
    logger = Logger(tmp_path, [])
    for h in history:
        logger.log(h)
    with open(tmp_path / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert all(None not in row for row in rows)  # no row longer than the header
    assert [(r["epoch"], r["seed"], r["obstacle_q"]) for r in rows] == [
        ("1", "0", ""), ("1", "1", ""), ("2", "0", "0.5"), ("2", "1", "0.25"), ("3", "0", "0.75"), ("3", "1", "1.0")]
    written = (tmp_path / "metrics.csv").read_text()
    Logger(tmp_path, history)
    assert (tmp_path / "metrics.csv").read_text() == written


def test_seed_table_reads_back_the_history_the_logger_wrote(tmp_path):
    """mjx_debris/seed_table.py rebuilds train.py's history from metrics.csv (per-seed lists, task and epoch)."""
    from mjx_debris.seed_table import history_from_csv
    from mjx_debris.progress import Logger

    history = [{"task": t, "epoch": e, "env_steps": 10 * e, "wall_seconds": 1.5 * e, "episodes": [4, 0],
                "success_rate": [0.75, float("nan")], "return_c": [-1.0, -2.0]} for t, e in ((1, 1), (1, 2), (2, 1))]
    logger = Logger(tmp_path, [])
    for h in history:
        logger.log(h)
    back = history_from_csv(str(tmp_path / "metrics.csv"))
    assert [(h["task"], h["epoch"], h["wall_seconds"], h["episodes"], h["return_c"]) for h in back] == [
        (h["task"], h["epoch"], h["wall_seconds"], h["episodes"], h["return_c"]) for h in history]
    assert all(h["success_rate"][0] == 0.75 and np.isnan(h["success_rate"][1]) for h in back)


def test_seed_table_draws_a_runs_figures_from_its_metrics_csv(tmp_path):
    from mjx_debris import seed_table
    from mjx_debris.progress import Logger

    logger = Logger(tmp_path, [])
    for t, epochs in ((1, 12), (2, 12)):
        for e in range(1, epochs + 1):
            logger.log({"task": t, "epoch": e, "env_steps": 40 * e, "wall_seconds": 2.0 * e + 30 * (t - 1),
                        "episodes": [4, 4], "success_rate": [0.5, 1.0], "collision_rate": [0.25, 0.0],
                        "return_c": [-3.0, 2.0]})
    seed_table.main([str(tmp_path / "metrics.csv"), "--keys", "success_rate", "--figures", str(tmp_path / "figures")])
    names = {"task1_capture_reward.png", "task2_capture_reward.png", "task2_success.png", "time_to_solve.png"}
    assert {p.name for p in (tmp_path / "figures").iterdir()} == names
    assert all((tmp_path / "figures" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in names)


def test_seed_table_reads_the_demonstration_epochs_from_the_preset(tmp_path, capsys):
    """Without a config.json beside metrics.csv, --preset names the run's config: the guided presets' 42 epochs of
    warm-up and demonstrations (all captured here) cannot solve task 2, and the actor's 10 after them (half) do not."""
    from mjx_debris import seed_table
    from mjx_debris.progress import Logger
    from mjx_debris.solved import RATE_WINDOW

    logger = Logger(tmp_path, [])
    for e in range(1, 53):
        rate = 1.0 if e <= 42 else 0.5
        logger.log({"task": 2, "epoch": e, "env_steps": 40 * e, "wall_seconds": 2.0 * e, "episodes": [4],
                    "success_rate": [rate], "collision_rate": [0.0], "return_c": [-1.0]})
    solved = {}
    for preset in ("paper", "shielded"):
        seed_table.main([str(tmp_path / "metrics.csv"), "--task", "2", "--keys", "success_rate", "--preset", preset])
        solved[preset] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["seeds"][0]
    assert solved["paper"]["epoch"] == RATE_WINDOW and solved["shielded"] is None


def test_seed_table_windows_weight_each_epoch_by_its_episodes():
    """--window: 3 of 4 episodes and 0 of 1 pool to 3 of 5, an epoch without episodes adds nothing, a window
    without any is NaN; --spans pools the epochs it names."""
    from mjx_debris.seed_table import pooled, windowed

    nan = float("nan")
    rows = {1: {"episodes": [4, 0], "success_rate": [0.75, nan]}, 2: {"episodes": [1, 0], "success_rate": [0.0, nan]},
            3: {"episodes": [0, 2], "success_rate": [nan, 0.5]}}
    (f1, l1, n1, v1, all1), (f2, l2, n2, v2, all2) = windowed(rows, "success_rate", 2)
    assert (f1, l1, f2, l2) == (1, 2, 3, 3)
    assert list(n1) == [5, 0] and v1[0] == pytest.approx(0.6) and np.isnan(v1[1]) and all1 == pytest.approx(0.6)
    assert list(n2) == [0, 2] and np.isnan(v2[0]) and v2[1] == pytest.approx(0.5) and all2 == pytest.approx(0.5)
    ((first, last, n, v, pooled_all),) = pooled(rows, "success_rate", [(1, 3)])  # --spans 1-3: 3 of 5 and 1 of 2
    assert (first, last, list(n)) == (1, 3, [5, 2]) and list(v) == pytest.approx([0.6, 0.5])
    assert pooled_all == pytest.approx(4 / 7)


def test_summary_rates_come_from_the_last_epochs_not_the_whole_task():
    from mjx_debris.solved import final_rate
    # Task 1's synchronous episodes end every 10th epoch: the last 10 epochs (50-59) hold one such epoch.
    history = [{"task": 1, "episodes": [256, 256] if e % 10 == 0 else [0, 0],
                "success_rate": [e / 100, e / 50] if e % 10 == 0 else [float("nan")] * 2} for e in range(1, 60)]
    assert final_rate(history, 1, "success_rate") == pytest.approx((0.5 + 1.0) / 2)
    # Seeds weighted by their episodes: 3 of 4 and 1 of 1 make 4 of 5.
    history += [{"task": 2, "episodes": [4, 1], "success_rate": [0.75, 1.0]}]
    assert final_rate(history, 2, "success_rate") == pytest.approx(0.8)
    assert final_rate(history[:9], 1, "success_rate") is None  # no episode ended yet


def test_time_to_solve_is_the_first_full_window_past_the_bars(tmp_path):
    from mjx_debris import config, solved
    from mjx_debris.solved import figures, time_to_solve
    nan = float("nan")
    # Task 1, 2 seeds, episodes ending every 10th epoch: seed 0 passes 0.9 at epoch 20, seed 1 at epoch 30.
    rates = {10: [0.5, 0.2], 20: [0.95, 0.6], 30: [1.0, 0.92]}
    history = [{"task": 1, "epoch": e, "wall_seconds": 2.0 * e, "episodes": [256, 256] if e in rates else [0, 0],
                "success_rate": rates.get(e, [nan, nan]), "collision_rate": [0.0, 0.0] if e in rates else [nan, nan],
                "return_c": [-10.0, -20.0] if e in rates else [nan, nan]} for e in range(1, 31)]
    assert time_to_solve(history, 1) == {"seeds": [{"epoch": 20, "episodes": 512, "wall_seconds": 40.0},
                                                   {"epoch": 30, "episodes": 768, "wall_seconds": 60.0}],
                                         "all_seeds_wall_seconds": 60.0}
    # Task 2: seed 0 captures every episode from epoch 1 but counts only once 10 epochs are in the window; seed 1
    # succeeds as often with 2% debris collisions, above the 1% bar: not solved, so not all seeds are.
    history += [{"task": 2, "epoch": e, "wall_seconds": 60.0 + e, "episodes": [4, 4], "success_rate": [1.0, 0.95],
                 "collision_rate": [0.0, 0.02], "return_c": [5.0, 4.0]} for e in range(1, 13)]
    assert time_to_solve(history, 2) == {"seeds": [{"epoch": 10, "episodes": 40, "wall_seconds": 70.0}, None],
                                         "all_seeds_wall_seconds": None}
    assert time_to_solve(history[:5], 1) == {"seeds": [None, None], "all_seeds_wall_seconds": None}  # < 10 epochs
    # With its first 11 epochs the planner's demonstrations (acting_from 12), task 2 counts from epoch 12 alone: its
    # window is not yet full, so seed 0 is not solved either; from epoch 3 on, at epoch 12 after 48 episodes.
    assert time_to_solve(history, 2, acting_from=12) == {"seeds": [None, None], "all_seeds_wall_seconds": None}
    assert time_to_solve(history, 2, acting_from=3)["seeds"][0] == {"epoch": 12, "episodes": 48, "wall_seconds": 72.0}
    # Every epoch a demonstration (a run that ends inside them): each seed unsolved, none missing.
    assert time_to_solve(history, 2, acting_from=13) == {"seeds": [None, None], "all_seeds_wall_seconds": None}
    guided = config.PRESETS["guided"]
    assert [solved.first_acting_epoch(c, t) for c in (config.Config(), guided) for t in (1, 2)] == [1, 1, 1, 43]
    made = figures(tmp_path, config.Config(), history, {t: time_to_solve(history, t) for t in (1, 2)})
    assert tmp_path / "time_to_solve.png" in made
    assert (tmp_path / "time_to_solve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_checkpoint_written_before_a_field_existed_resumes_with_its_default():
    from mjx_debris import checkpoint, config, run
    cfg = config.PRESETS["guided"]
    saved = checkpoint.config_to_json(cfg)
    assert run.matches_saved(saved, cfg)
    del saved["env"]["shield"]  # a run from before env.shield (default False) was added
    assert run.matches_saved(saved, cfg)
    assert not run.matches_saved(saved, config.Config())  # another preset
    saved["env"]["shield"] = True
    assert not run.matches_saved(saved, cfg)
    del saved["env"]["task"]["family"]  # a run from before the scene families drew the behind family's scenes
    assert config.from_dict(config.Config, saved).env.task.family == "behind"


def test_sigkill_then_resume_reproduces_the_uninterrupted_run(finished_run, tmp_path, cache_env):
    """Killed after task 2's first checkpoint, so that the resume restores a task-2 carry (buffers, envs, keys)
    and skips task 1 without compiling it."""
    reference, _ = finished_run
    out = tmp_path / "b"
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *TINY, "--out", str(out)], cwd=ROOT,
                            env=cache_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None:
        if (out / "checkpoints" / str(TASK1_EPOCHS + 1)).is_dir():  # orbax renames a checkpoint when complete
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    r = run("train.py", *TINY, "--out", str(out), "--resume", env=cache_env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "resumed task 2 at epoch" in r.stdout
    assert metric_lines(out) == metric_lines(reference)


def test_resume_of_a_finished_run_traces_no_epoch(finished_run, tmp_path, cache_env, second_clone):
    """--resume on a run that ended restores its last checkpoint and writes the same summary without tracing an
    epoch function (JAX_LOG_COMPILES names each function it traces; the epoch's is `sharded`), after the run folder
    moved, from another clone."""
    reference, first = finished_run
    out = moved(reference, tmp_path / "done")  # and from another clone, in another working directory
    r = run("train.py", *TINY, "--out", str(out), "--resume", env=cache_env | {"JAX_LOG_COMPILES": "1"},
            clone=second_clone, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "compiling" not in r.stdout and "sharded" not in r.stderr, r.stdout[-2000:]
    before, after = ({k: v for k, v in json.loads(x.stdout.strip().splitlines()[-1]).items()
                      if k not in ("out", "wall_seconds", "figures")} for x in (first, r))
    assert after == before
    assert metric_lines(out) == metric_lines(reference)


def test_ctrl_c_writes_a_checkpoint_and_prints_the_resume_command(tmp_path, cache_env):
    """With a task-2 reward constant of its own (k_o4), so that task 1 comes from the shared cache and Ctrl-C comes
    while task 2 still compiles in its thread (CI saw that teardown crash with SIGSEGV)."""
    out = tmp_path / "c"
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *TINY, "--env.k-o4", "11", "--out", str(out)],
                            cwd=ROOT, env=cache_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 600
    while time.time() < deadline and not ((out / "metrics.jsonl").exists() and (out / "metrics.jsonl").read_text()):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr[-3000:]
    assert "--resume" in stdout and "checkpoint" in stdout
    assert '"interrupted": true' in stdout
    steps = [int(p.name) for p in (out / "checkpoints").iterdir() if p.name.isdigit()]
    assert steps and max(steps) < EPOCHS


def test_eval_reports_json(finished_run, cache_env, second_clone, tmp_path):
    """One eval.py run, with exploration noise, of the run moved elsewhere, from another clone and working
    directory, its rollout the program that train.py compiled for its final evaluation (a persistent-cache hit:
    the noise is an input); that the noise moves the same starts elsewhere through the same compiled rollout is
    tests/test_learning.py's."""
    out = moved(finished_run[0], tmp_path / "moved" / "run")
    r = run("eval.py", str(out), "--episodes", "4", "--noise", "0.1", env=cache_env | {"JAX_LOG_COMPILES": "1"},
            clone=second_clone, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "cache hit for 'jit_evaluation_rollout'" in r.stderr, r.stderr[-3000:]
    assert "MISS for 'jit_evaluation_rollout'" not in r.stderr
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert last["episodes"] == 4 and last["task"] == 2 and last["noise"] == 0.1
    header = next(line for line in r.stdout.splitlines() if "success_rate" in line)
    assert "self_collision_rate" in header and "mean_time_to_capture_s" in header  # no name cut short
    assert 0 <= last["success_rate"] <= 1 and 0 <= last["collision_rate"] <= 1 and last["mean_final_distance"] > 0
    report = json.loads((out / "eval_train_noise0.1.json").read_text())
    assert len(report["per_seed"]) == 1 and "min_manipulability" in report["overall"] and report["noise"] == 0.1


def snapshot(folder):
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_eval_errors_are_one_line_and_touch_nothing(finished_run, tmp_path, cache_env):
    out, _ = finished_run
    empty = tmp_path / "empty"
    (empty / "checkpoints").mkdir(parents=True)
    corrupt = tmp_path / "corrupt"
    shutil.copytree(out, corrupt)
    for meta in (corrupt / "checkpoints").glob("*/meta/metadata"):
        meta.write_text("{not json")
    mismatch = tmp_path / "mismatch"
    shutil.copytree(out, mismatch)
    for meta in (mismatch / "checkpoints").glob("*/meta/metadata"):
        m = json.loads(meta.read_text())
        m["config"]["td3"]["actor_hidden"] = [32, 32]
        meta.write_text(json.dumps(m))
    cases = [(tmp_path / "missing", "no such file"), (tmp_path, "no checkpoints/ folder"),
             (empty, "holds no checkpoint"), (corrupt, "corrupt checkpoint"), (mismatch, "does not match")]
    for path, message in cases:
        before = snapshot(path) if path.exists() else None
        r = run("eval.py", str(path), "--episodes", "2", env=cache_env)
        assert r.returncode == 2, (path, r.stderr[-2000:])
        assert message in r.stderr and "Traceback" not in r.stderr, (message, r.stderr[-2000:])
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert (snapshot(path) if path.exists() else None) == before
