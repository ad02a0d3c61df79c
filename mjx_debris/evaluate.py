"""Deterministic evaluation of a saved policy: N parallel episodes per seed, first episode of each env only."""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from mjx_debris import checkpoint, compose, env as env_lib, model, sharding, td3, training, video as video_lib
from mjx_debris.config import Config, from_dict

SCENARIOS = ("train", "far_targets", "light_base", "heavy_base", "steep_obstacle")


class EvalError(RuntimeError):
    """A problem with the checkpoint or the request, reported as one line."""


def scenario_config(cfg: Config, scenario: str) -> Config:
    """The training config, changed for a scenario the policy was not trained on."""
    task_cfg = cfg.env.task
    if scenario == "train":
        return cfg
    if scenario == "far_targets":  # capture points from a different (wider, farther) random range
        task_cfg = dataclasses.replace(task_cfg, workspace_radius=1.5 * task_cfg.workspace_radius,
                                       capture_distance=(task_cfg.capture_distance[1], task_cfg.capture_distance[1]
                                                         + 0.15))
        return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, task=task_cfg))
    if scenario in ("light_base", "heavy_base"):
        factor = 0.5 if scenario == "light_base" else 2.0
        return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, base_mass=factor * cfg.model.base_mass))
    if scenario == "steep_obstacle":  # the box turned further across the straight path
        hi = task_cfg.face_angle[1]
        task_cfg = dataclasses.replace(task_cfg, face_angle=(hi, min(hi + 0.3, np.pi)))
        return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, task=task_cfg))
    raise EvalError(f"--scenario {scenario!r}: unknown; choose one of {', '.join(SCENARIOS)}")


def load(path: pathlib.Path, step: int | None = None):
    """(config, task, step, agents) of the checkpoint in run directory `path` (or its checkpoints/ folder)."""
    if not path.exists():
        raise EvalError(f"{path}: no such file or directory")
    run_dir = path.parent if path.name == "checkpoints" else path
    if not (run_dir / "checkpoints").is_dir():
        raise EvalError(f"{path}: no checkpoints/ folder here; pass a directory written by train.py --out")
    mngr = checkpoint.manager(run_dir / "checkpoints")
    try:
        return _restore_agents(mngr, run_dir, step)
    finally:
        mngr.close()  # orbax's background threads must stop before the interpreter exits


@dataclasses.dataclass(frozen=True)
class Policy:
    """One seed's trained actor mu(s) from a run, deterministic: `policy(obs_c)` for a task-1 policy,
    `policy(obs_c, obs_o)` for a task-2 one (s_c of eq. 30, s_o of eqs. 31-33, as `env.State` holds them); leading
    batch axes are kept. Returns the action in [-1, 1]^6, the scaled ee body twist the env turns into a target
    pose by eq. (29)."""

    agent: td3.TD3State
    task: int
    step: int
    config: Config

    @property
    def obs_o_size(self) -> int:
        return env_lib.obs_o_size(self.config.env) if self.task == 2 else 0

    def __call__(self, obs_c, obs_o=None) -> np.ndarray:
        obs_c = np.asarray(obs_c, np.float32)
        if obs_c.shape[-1:] != (env_lib.OBS_C_SIZE,):
            raise ValueError(f"obs_c has shape {obs_c.shape}: its last axis must be s_c's {env_lib.OBS_C_SIZE}")
        if self.task == 1:
            obs_o = np.zeros(obs_c.shape[:-1] + (0,), np.float32)
        elif obs_o is None or np.shape(obs_o)[-1:] != (self.obs_o_size,):
            raise ValueError(f"a task-2 policy also takes obs_o, its last axis s_o's {self.obs_o_size} "
                             f"(given: {None if obs_o is None else np.shape(obs_o)})")
        return np.asarray(_deterministic_act(self.agent, obs_c, np.asarray(obs_o, np.float32), self.task == 2))


@functools.partial(jax.jit, static_argnums=3)
def _deterministic_act(agent, obs_c, obs_o, use_obstacle):
    return td3.act(agent, obs_c, obs_o, jax.random.PRNGKey(0), 0.0, use_obstacle)


def load_policy(run_dir: str | pathlib.Path, step: int | None = None, seed: int = 0) -> Policy:
    """The deterministic policy of seed `seed` in the latest checkpoint (or checkpoint `step`) of a train.py run."""
    cfg, task, step, agents = load(pathlib.Path(run_dir), step)
    seeds = jax.tree.leaves(agents)[0].shape[0]
    if not 0 <= seed < seeds:
        raise EvalError(f"seed {seed}: the run trained seeds 0..{seeds - 1}")
    return Policy(jax.tree.map(lambda x: x[seed], agents), task, step, cfg)


def _restore_agents(mngr, run_dir: pathlib.Path, step: int | None):
    if mngr.latest_step() is None:
        raise EvalError(f"{run_dir / 'checkpoints'}: holds no checkpoint")
    try:
        step, meta = checkpoint.read_meta(mngr, step)
        cfg = from_dict(Config, meta["config"])
    except (checkpoint.CheckpointError, KeyError, TypeError) as e:
        raise EvalError(f"{run_dir}: corrupt checkpoint ({e})") from None
    one_device = sharding.make_mesh(jax.devices()[:1])  # restores any saved device count
    like = training.abstract_seeds(compose.make_task(cfg, model.load(cfg.model), meta["task"], one_device))
    try:
        carry = checkpoint.restore(mngr, step, like)
    except checkpoint.CheckpointError as e:
        raise EvalError(str(e)) from None
    return cfg, meta["task"], step, carry.agent


def rollout(agents: td3.TD3State, env: env_lib.Env, episodes: int, keys: jax.Array, steps: int,
            poses: bool = False, noise: float | jnp.ndarray = 0.0):
    """`episodes` episodes of each seed's policy (`agents` and `keys` stacked along a leading seed axis), per-env
    first episode: deterministic at noise 0, else with exploration noise eps_1 ~ N(0, noise^2) on every action as
    in training (`td3.act`). Returns time-major records (steps, seeds, episodes, ...); an env's records after its
    first episode ended (active False) describe no episode (`Env.step_batch_to_end`).

    With `poses`, the records also hold qpos and the mocap poses (capture point, debris) each step starts from.
    The seed axis is vmapped inside the scan: a scan under a seed vmap would trace the env step twice (the
    batching fixpoint of its partly unbatched carry).
    """
    use_obstacle = env.task == 2
    fold_in = jax.vmap(jax.random.fold_in, (0, None))  # each seed's key with one shared number
    k_noise = fold_in(keys, 1)  # the starts keep split(key, episodes)
    act = jax.vmap(lambda a, obs_c, obs_o, k: td3.act(a, obs_c, obs_o, k, noise, use_obstacle))

    def body(carry, t):
        state, active = carry
        action = act(agents, state.obs_c, state.obs_o, fold_in(k_noise, t))
        new = jax.vmap(env.step_batch_to_end)(state, action)  # records end at each env's first episode
        done = new.terminated | new.truncated
        m = new.metrics
        record = {"active": active, "done": done & active, "success": new.final["success"],
                  "collision": new.terminated & ~new.final["success"] & ~m["nan"], "distance": m["distance"],
                  "self_collision": m["self_collision"], "manipulability": m["manipulability"],
                  "field_active": m["field_active"], "return_c": new.final["return_c"],
                  "return_o": new.final["return_o"], "length": new.final["length"], "captured": m["distance"] <= env.cfg.zeta,
                  "nan": m["nan"]}
        if poses:
            record.update(qpos=state.data.qpos, mocap_pos=state.data.mocap_pos, mocap_quat=state.data.mocap_quat)
        return (new, active & ~done), record

    state = jax.vmap(lambda key: jax.vmap(env.reset)(jax.random.split(key, episodes)))(keys)
    _, rec = jax.lax.scan(body, (state, jnp.ones((keys.shape[0], episodes), bool)), jnp.arange(steps))
    return rec


def episode_poses(rec: dict, episodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """qpos, mocap_pos, mocap_quat of the steps of the first `episodes` episodes of one seed's time-major records
    (`rollout(..., poses=True)`), one episode after the other."""
    steps = [np.flatnonzero(rec["active"][:, e]) for e in range(episodes)]
    return tuple(np.concatenate([np.asarray(rec[k])[t, e] for e, t in enumerate(steps)])
                 for k in ("qpos", "mocap_pos", "mocap_quat"))


def summarize(rec: dict, control_period: float, task: int) -> dict:
    """Success, collision and tracking statistics of one seed's records (time-major, first episodes only). The
    distances average over the episodes that stayed finite: one that ended in a NaN reset counts in nan_resets,
    and its diverging steps before the reset would swamp the means."""
    r = {k: np.asarray(v) for k, v in rec.items()}
    active, done = r["active"], r["done"]
    finite = ~(r["nan"] & active).any(axis=0)
    end = np.argmax(done, axis=0)  # first done step of each env
    envs = np.arange(done.shape[1])
    at_end = lambda k: r[k][end, envs]  # noqa: E731
    captured = r["captured"] & active
    first_capture = np.where(captured.any(axis=0), np.argmax(captured, axis=0) + 1, -1)
    n = done.shape[1]
    return {
        "episodes": n,
        "success_rate": float(at_end("success").mean()),
        "collision_rate": float(at_end("collision").mean()) if task == 2 else 0.0,
        "self_collision_rate": float((r["self_collision"] & active).any(axis=0).mean()),
        "mean_time_to_capture_s": (float(first_capture[first_capture > 0].mean() * control_period)
                                   if (first_capture > 0).any() else None),
        "mean_final_distance": float(at_end("distance")[finite].mean()) if finite.any() else None,
        "mean_distance": (float(np.where(active, r["distance"], 0.0)[:, finite].sum() / active[:, finite].sum())
                          if finite.any() else None),
        "min_manipulability": float(np.where(active, r["manipulability"], np.inf).min()),
        "singularity_field_activations": int((r["field_active"] & active).sum()),
        "return_c": float(at_end("return_c").mean()),
        "return_o": float(at_end("return_o").mean()),
        "nan_resets": int((r["nan"] & active).sum()),
    }


def eval_env(cfg: Config, task: int, scenario: str = "train", shield: bool = False):
    """(config, robot, env) that `evaluate` runs a policy of `cfg` in: the scenario's config, through the shield
    where `shield` or the config asks (`compose.make_env`)."""
    ecfg = scenario_config(cfg, scenario)
    if shield:
        ecfg = dataclasses.replace(ecfg, env=dataclasses.replace(ecfg.env, shield=True))
    robot = model.load(ecfg.model)
    return ecfg, robot, compose.make_env(robot, ecfg, task)


def rollout_program(env: env_lib.Env, episodes: int, poses: bool = False):
    """`rollout` jitted as `evaluate` runs it: (agents, keys, noise) -> records."""
    def evaluation_rollout(agents, keys, noise):
        return rollout(agents, env, episodes, keys, env.cfg.episode_steps, poses=poses, noise=noise)

    return jax.jit(evaluation_rollout)


def rollout_inputs(agents_like) -> tuple:
    """The abstract (agents, keys, noise) of `rollout_program` for the seeds of `agents_like` (arrays or shapes)."""
    agents = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), agents_like)
    seeds = jax.tree.leaves(agents)[0].shape[0]
    return agents, jax.eval_shape(lambda: jax.random.split(jax.random.PRNGKey(0), seeds)), \
        jax.ShapeDtypeStruct((), jnp.float32)


def lowered_rollout(env: env_lib.Env, agents_like, episodes: int, poses: bool = False) -> jax.stages.Lowered:
    """`rollout_program` lowered on abstract inputs from cleared caches: the same program, and so the same
    persistent-cache entry, in train.py's final evaluation (compiled while its last task trains) and in a later
    eval.py of the run (a program traced after others shares their cached pieces and comes out different)."""
    jax.clear_caches()
    return rollout_program(env, episodes, poses).lower(*rollout_inputs(agents_like))


def report_path(run_dir: pathlib.Path, report: dict) -> pathlib.Path:
    """RUN_DIR/eval_SCENARIO.json, with _shield for a shielded policy and _noiseSTD for a noisy one, so that evals
    of one run with other settings do not overwrite each other."""
    shield = "_shield" if report["shield"] else ""
    noise = f"_noise{report['noise']:g}" if report["noise"] else ""
    return run_dir / f"eval_{report['scenario']}{shield}{noise}.json"


def evaluate(path: str | pathlib.Path, episodes: int = 64, task: int | None = None, seed: int = 0,
             scenario: str = "train", step: int | None = None, video: pathlib.Path | None = None, video_episodes: int = 1,
             noise: float = 0.0, shield: bool = False, program=None) -> dict:
    """The report: per seed and overall statistics of the checkpoint's policies, acting with exploration noise of
    std `noise` (0: the deterministic policy mu(s)), through the shield (`compose.make_env`) where the config or `shield` asks.
    With `video`, the first `video_episodes` of seed 0's evaluated episodes are rendered there (`video.render`: MP4,
    else a PNG strip), and the report's "video" names the file written. `program`: the rollout compiled ahead of
    time (`lowered_rollout` of the same env and episodes, without video), as train.py's final evaluation passes it."""
    if not (isinstance(episodes, int) and episodes >= 1):
        raise EvalError(f"--episodes {episodes}: must be an integer >= 1")
    if not 1 <= video_episodes <= episodes:
        raise EvalError(f"--video-episodes {video_episodes}: must be between 1 and --episodes {episodes}")
    if not noise >= 0:
        raise EvalError(f"--noise {noise}: must be >= 0")
    path = pathlib.Path(path)
    cfg, trained_task, step, agents = load(path, step)
    task = trained_task if task is None else task
    if task != trained_task:
        raise EvalError(f"--task {task}: the checkpoint holds a task-{trained_task} policy "
                        f"(its actor sees {'s_c' if trained_task == 1 else 's_c and s_o'})")
    if shield and task != 2:
        raise EvalError(f"--shield: filters task-2 actions only (the box); this is a task-{task} policy")
    ecfg, robot, env = eval_env(cfg, task, scenario, shield)
    seeds = jax.tree.leaves(agents)[0].shape[0]
    keys = jax.random.split(jax.random.PRNGKey(seed), seeds)
    if program is None:
        program = lowered_rollout(env, agents, episodes, poses=video is not None).compile()
    recs = jax.device_get(program(agents, keys, jnp.float32(noise)))
    per_seed = [summarize(jax.tree.map(lambda x: x[:, s], recs), ecfg.env.control_period, task)
                for s in range(seeds)]
    overall = {k: (float(np.mean([p[k] for p in per_seed if p[k] is not None]))
                   if any(p[k] is not None for p in per_seed) else None) for k in per_seed[0]}
    overall["episodes"] = episodes * seeds
    report = {"checkpoint": str(path), "step": step, "task": task, "scenario": scenario, "noise": noise,
              "shield": ecfg.env.shield,
              "per_seed": per_seed, "overall": overall}
    if video is not None:
        poses = episode_poses(jax.tree.map(lambda x: x[:, 0], recs), video_episodes)
        report["video"] = str(video_lib.render(video, robot, *poses, fps=1.0 / ecfg.env.control_period))
    return report
