"""The host side of training: output directory, progress, metrics files, checkpoints, resume, signals, figures.

Everything between two jit-compiled epochs happens here; nothing here runs inside an epoch.
"""

from __future__ import annotations

import concurrent.futures
import csv
import json
import pathlib
import shutil
import signal
import sys
import threading
import time

import jax
import numpy as np

from mjx_debris import checkpoint, compose, model, plots, sharding, training
from mjx_debris.config import Config, from_dict


class RunError(RuntimeError):
    """A problem the user must fix (bad config, existing output, failed run); printed as one line per problem."""


def validate(cfg: Config) -> None:
    bad = cfg.problems() + sharding.problems(cfg.train.num_envs, sharding.make_mesh())
    if bad:
        raise RunError("invalid configuration:\n  " + "\n  ".join(bad))


MARKER = ".mjx-debris-run"  # train.py's mark on every folder it writes: only such a folder is ever emptied
FIGURES = {"task1_reward": "task1_capture_reward.png", "task2_reward": "task2_capture_reward.png",
           "task2_success": "task2_success.png", "time_to_solve": "time_to_solve.png"}
# What train.py (and eval.py's default reports) write into a run folder: all that replacing a run removes
RUN_OUTPUTS = (MARKER, "config.json", "metrics.jsonl", "metrics.csv", "summary.json", "checkpoints", "tensorboard",
               *FIGURES.values(), "eval_*.json")


def has_checkpoint(out: pathlib.Path) -> bool:
    """Whether `out/checkpoints` holds a finished checkpoint (orbax renames a step's folder to its number when done)."""
    folder = out / "checkpoints"
    return folder.is_dir() and any(p.name.isdigit() for p in folder.iterdir())


def prepare_output(out: pathlib.Path, resume: bool, force: bool) -> None:
    """Check `out` and make it ready: a run of train.py's with a checkpoint is replaced only with `force`, one that
    stopped before its first checkpoint is started again, and a folder holding anything else is never touched."""
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out}: is a file; name a folder (new, empty, or a run of train.py's)")
    if resume:
        if not has_checkpoint(out):
            raise RunError(f"--resume: no checkpoints in {out}" + (
                " (its run stopped before its first checkpoint: start it again without --resume)"
                if (out / MARKER).is_file() else ""))
        return
    if out.is_dir() and any(out.iterdir()):
        if not (out / MARKER).is_file():
            raise RunError(f"--out {out}: holds files train.py did not write, which it never deletes (--force "
                           "included); name a new or empty folder")
        if has_checkpoint(out) and not force:
            raise RunError(f"{out} already holds a run; pass --resume to continue it or --force to replace it")
        for pattern in RUN_OUTPUTS:  # the user's own files in the folder stay
            for path in out.glob(pattern):
                shutil.rmtree(path) if path.is_dir() else path.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / MARKER).write_text("a run folder of mjx-debris' train.py; --force replaces only its outputs\n")
    except OSError as e:
        raise RunError(f"--out {out}: cannot write there ({e.strerror or e})") from None


def seed_mean(values) -> float:
    """Mean over seeds of one metric, ignoring NaN (a seed that ended no episode); NaN where all are."""
    v = np.asarray(values, float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def _to_host(metrics: dict) -> dict:
    return {k: np.asarray(v).tolist() for k, v in jax.device_get(metrics).items()}


class Logger:
    """metrics.jsonl (one object per epoch, per-seed lists), metrics.csv (one row per epoch and seed), TensorBoard."""

    def __init__(self, out: pathlib.Path, history: list[dict]):
        self.out = out
        with open(out / "metrics.jsonl", "w") as f:
            f.writelines(json.dumps(h) + "\n" for h in history)
        self.rows, self.fields = [], []
        self._add([row for h in history for row in self._rows(h)])
        self._write_csv()
        try:
            from tensorboardX import SummaryWriter
            self.tb = SummaryWriter(str(out / "tensorboard"))
        except ImportError:
            self.tb = None

    @staticmethod
    def _rows(h: dict):
        seeds = len(h["episodes"])
        for s in range(seeds):
            yield {k: (v[s] if isinstance(v, list) else v) for k, v in h.items()} | {"seed": s}

    def _add(self, rows: list[dict]) -> bool:
        """Keep `rows`; True when they bring columns the csv lacks (task 2 adds the obstacle critic's)."""
        self.rows += rows
        new = list(dict.fromkeys(k for row in rows for k in row if k not in self.fields))
        self.fields += new
        return bool(new)

    def _write_csv(self):
        """The whole csv, one column per field seen so far (empty where a row lacks it)."""
        if not self.rows:
            return
        with open(self.out / "metrics.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields, restval="")
            w.writeheader()
            w.writerows(self.rows)

    def log(self, h: dict) -> None:
        with open(self.out / "metrics.jsonl", "a") as f:
            f.write(json.dumps(h) + "\n")
        new = list(self._rows(h))
        if self._add(new):  # the first rows, or new columns: the whole file with its header
            self._write_csv()
        else:
            with open(self.out / "metrics.csv", "a", newline="") as f:
                csv.DictWriter(f, fieldnames=self.fields, restval="").writerows(new)
        if self.tb is not None:
            for k, v in h.items():
                value = seed_mean(v) if isinstance(v, list) else float("nan")
                if np.isfinite(value):  # rates are NaN in epochs that ended no episode
                    self.tb.add_scalar(f"task{h['task']}/{k}", value, h["env_steps"])
            self.tb.flush()


class Interrupt:
    """SIGINT/SIGTERM set a flag: the loop checkpoints after the current epoch and exits, or, while it waits for a
    program to compile (nothing owed yet), stops at once. A second signal raises KeyboardInterrupt."""

    def __init__(self):
        self.requested, self.name, self.waiting = False, "", False
        self._old = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}

    def _handle(self, signum, _frame):
        if self.requested:  # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.requested, self.name = True, signal.Signals(signum).name
        if not self.waiting:
            print(f"\n{self.name}: finishing this epoch and writing a checkpoint...", flush=True)

    def restore(self):
        for s, h in self._old.items():
            signal.signal(s, h)


RATE_WINDOW = 10  # epochs whose ended episodes make a rate: summary.json's rates and the windows of a solved task
# Issue #7's bars for a solved task: success >= 90% and, in task 2, debris collisions <= 1%
SOLVED_SUCCESS, SOLVED_COLLISIONS = 0.9, 0.01


def figures(out: pathlib.Path, cfg: Config, history: list[dict], solved: dict[int, dict]) -> list[pathlib.Path]:
    """The PNGs of a run; solved: `time_to_solve` of each task, as summary.json holds it."""
    made = [plots.reward_figure(history, 1, out / FIGURES["task1_reward"]),
            plots.reward_figure(history, 2, out / FIGURES["task2_reward"]),
            plots.success_figure(history, cfg.replay.episodes_per_interval, out / FIGURES["task2_success"])]
    panels = []
    for task in (1, 2):
        rows, success = window_rates(history, task, "success_rate")
        if rows:
            collisions = window_rates(history, task, "collision_rate")[1] if task == 2 else None
            panels.append({"task": task, "wall_seconds": [h["wall_seconds"] for h in rows], "success": success,
                           "collisions": collisions, "solved": solved[task], "window": RATE_WINDOW})
    if panels:
        made.append(plots.solved_figure(panels, SOLVED_SUCCESS, SOLVED_COLLISIONS, out / FIGURES["time_to_solve"]))
    return [p for p in made if p is not None]


def episode_rate(rows: list[dict], key: str, seed: int | slice = slice(None)) -> float | None:
    """Episode-weighted `key` over the episodes that ended in `rows` (of one seed, or all); None where none did."""
    if not rows:
        return None
    ended = np.array([h["episodes"] for h in rows], float)[:, seed]
    rate = np.nan_to_num(np.array([h[key] for h in rows], float))[:, seed]
    return float((rate * ended).sum() / ended.sum()) if ended.sum() > 0 else None


def final_rate(history: list[dict], task: int, key: str, window: int = RATE_WINDOW) -> float | None:
    """Episode-weighted `key` over the episodes that ended in the last `window` epochs of `task`, all seeds together
    (task 1's episodes all end in the same epoch, once every episode_steps / steps_per_epoch epochs)."""
    return episode_rate([h for h in history if h["task"] == task][-window:], key)


def window_rates(history: list[dict], task: int, key: str,
                 window: int = RATE_WINDOW) -> tuple[list[dict], np.ndarray]:
    """The epochs of `task` from its epoch `window` on, and per seed the episode-weighted `key` over the episodes
    that ended in the `window` epochs up to each: (epochs, seeds), NaN where none ended."""
    rows = [h for h in history if h["task"] == task]
    seeds = len(rows[0]["episodes"]) if rows else 0
    rates = np.full((max(len(rows) - window + 1, 0), seeds), np.nan)
    for i in range(window - 1, len(rows)):
        for seed in range(seeds):
            rate = episode_rate(rows[i + 1 - window:i + 1], key, seed)
            rates[i + 1 - window, seed] = np.nan if rate is None else rate
    return rows[window - 1:], rates


def first_acting_epoch(cfg: Config, task: int) -> int:
    """The task's first epoch (1-based) whose episodes the actor acts in: task 2's come after its warm-up and the
    planner's demonstrations (train.task2_demo_epochs) where there are any; 1 otherwise."""
    demo = cfg.train.task2_demo_epochs if task == 2 else 0
    return cfg.train.warmup_epochs + demo + 1 if demo else 1


def time_to_solve(history: list[dict], task: int, window: int = RATE_WINDOW, acting_from: int = 1) -> dict:
    """Per seed, the first epoch of `task` at which the episodes that ended in its last `window` epochs reached
    SOLVED_SUCCESS (in task 2 also at most SOLVED_COLLISIONS): {"epoch", "episodes" (the seed's episodes of the task
    up to then, demonstrations included), "wall_seconds"}, None where none did; "all_seeds_wall_seconds", when the
    last seed got there (None unless all did). Training episodes, exploration noise on; only the epochs from
    `acting_from` on (`first_acting_epoch`) fill the window, so a planner's demonstrations never solve a task."""
    acting = [h for h in history if h["task"] != task or h["epoch"] >= acting_from]
    rows, success = window_rates(acting, task, "success_rate", window)
    solved = success >= SOLVED_SUCCESS
    if task == 2:
        solved &= window_rates(acting, task, "collision_rate", window)[1] <= SOLVED_COLLISIONS
    episodes = [h["episodes"] for h in history if h["task"] == task]  # demonstrations included
    ended = np.cumsum(episodes, axis=0)[len(episodes) - len(rows):] if rows else None
    if not rows:  # no acting epoch fills a window yet: every seed unsolved
        solved = np.zeros((0, len(episodes[0]) if episodes else 0), bool)
    seeds = []
    for seed in range(solved.shape[1]):
        first = np.flatnonzero(solved[:, seed])
        seeds.append(None if not first.size else {"epoch": rows[first[0]]["epoch"],
                                                  "episodes": int(ended[first[0], seed]),
                                                  "wall_seconds": rows[first[0]]["wall_seconds"]})
    every = bool(seeds) and all(seeds)
    return {"seeds": seeds, "all_seeds_wall_seconds": max(s["wall_seconds"] for s in seeds) if every else None}


def solve_times(cfg: Config, history: list[dict]) -> dict[int, dict]:
    """`time_to_solve` of both tasks, each counting only its acting epochs (`first_acting_epoch`)."""
    return {t: time_to_solve(history, t, acting_from=first_acting_epoch(cfg, t)) for t in (1, 2)}


def device_peak_gib() -> float | None:
    """Peak bytes the first local device's allocator has held, in GiB; None where it does not say (CPU)."""
    peak = (jax.local_devices()[0].memory_stats() or {}).get("peak_bytes_in_use")
    return None if peak is None else peak / 2**30


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else \
        f"{seconds // 60}:{seconds % 60:02d}"


def _rate(value: float, width: int, spec: str) -> str:
    """A per-episode metric, or '-' in an epoch where no episode ended."""
    return format(value, spec).rjust(width) if np.isfinite(value) else "-".rjust(width)


def _progress(task: training.Task, h: dict, rate: float, eta_s: float) -> str:
    memory = "" if h["device_peak_gib"] is None else f" | peak {h['device_peak_gib']:.1f} GiB"
    return (f"task {h['task']} epoch {h['epoch']:>5}/{task.epochs} | {_clock(h['wall_seconds'])} elapsed, "
            f"ETA {_clock(eta_s)} | env steps {h['env_steps']:>11,} | {rate:>9,.0f} steps/s | "
            f"success {_rate(seed_mean(h['success_rate']), 4, '.2f')} | "
            f"collision {_rate(seed_mean(h['collision_rate']), 4, '.2f')} | "
            f"return_c {_rate(seed_mean(h['return_c']), 8, '8.2f')} | "
            f"return_o {_rate(seed_mean(h['return_o']), 7, '7.2f')}{memory}")


_compile_threads: list[threading.Thread] = []


def compiling() -> bool:
    """Whether a CompileAhead is still compiling. The interpreter's teardown aborts the process ("FATAL:
    exception not rethrown") if it stops a thread inside XLA's compiler, so train.py then exits with os._exit."""
    return any(t.is_alive() for t in _compile_threads)


class CompileAhead:
    """A task's epoch function and, for a task that starts afresh (`with_init`), its init, traced and compiled for
    their inputs' shapes in a daemon thread: task 2 compiles while task 1 trains, and the main thread only waits,
    so that it can report the wait and stop within a second on a signal (an interrupted run exits without waiting
    for the thread). XLA compiles the epoch and the init at once, off the GIL. Tracing holds the GIL, so a
    CompileAhead given `after` starts tracing once that one has been traced, during its compile. Each traces from
    cleared JAX caches: a program lowered after another one shares its cached pieces and comes out different, so
    that task 2's would miss the persistent compilation cache when a resume starts in task 2."""

    def __init__(self, task: training.Task, with_init: bool, after: CompileAhead | None = None):
        self.task, self.with_init = task, with_init
        self.phase = "waiting for task 1 to trace" if after is not None else "tracing"
        self._result = self._init = None
        self.traced = threading.Event()
        self._thread = threading.Thread(target=self._compile, args=(task, after), daemon=True)
        self._thread.start()
        _compile_threads.append(self._thread)

    def _compile(self, task: training.Task, after: CompileAhead | None) -> None:
        try:
            if after is not None:
                after.traced.wait()
            self.phase = "tracing"
            jax.clear_caches()
            lowered = task.epoch_fn.lower(training.abstract_seeds(task))
            init = task.init_fn.lower(*training.abstract_init_inputs(task)) if self.with_init else None
            self.traced.set()
            self.phase = "compiling with XLA"
            if init is None:
                self._result = lowered.compile()
            else:
                with concurrent.futures.ThreadPoolExecutor(1) as pool:
                    init_compiled = pool.submit(init.compile)
                    self._result = lowered.compile()
                    self._init = init_compiled.result()
        except BaseException as e:  # re-raised in the main thread by get()
            self._result = e
        finally:
            self.traced.set()

    def describe(self) -> str:
        programs = "epoch and init" if self.with_init else "epoch"
        return f"task {self.task.task}'s {programs} ({self.phase})"

    def ready(self) -> bool:
        return not self._thread.is_alive()

    def wait(self, interrupt: Interrupt, started: float) -> bool:
        """Block until compiled, printing which programs and the seconds so far (one line rewritten on a terminal,
        a line every 15 s otherwise); False as soon as `interrupt` is requested."""
        t0, shown, tty = time.perf_counter(), 0.0, sys.stdout.isatty()
        interrupt.waiting = True
        try:
            while not self.ready() and not interrupt.requested:
                self._thread.join(0.25)
                waited = time.perf_counter() - t0
                line = f"compiling {self.describe()}: {waited:.0f} s, {_clock(time.perf_counter() - started)} elapsed"
                if tty:
                    print(f"\r{line}   ", end="", flush=True)
                elif waited - shown >= 15:
                    print(line, flush=True)
                    shown = waited
            if tty:
                print(flush=True)
        finally:
            interrupt.waiting = False
        return not interrupt.requested

    def get(self):
        """The compiled epoch function (blocks until it is compiled; re-raises a failed compile)."""
        self._thread.join()
        if isinstance(self._result, BaseException):
            raise self._result
        return self._result

    def init_seeds(self, key: jax.Array, agents) -> training.Carry:
        """`training.init_seeds` of the task through its init compiled here (blocks until both are compiled)."""
        self.get()
        return training.init_seeds(self.task, key, agents, self._init)


def _stopped(problem: str, out: pathlib.Path, saved: int | None) -> RunError:
    """A failed write (a full disk, a lost mount) as one line: what failed and which checkpoint is intact."""
    kept = (f"checkpoint {saved} in {out / 'checkpoints'} is intact; free space, then continue with --resume"
            if saved is not None else "no checkpoint had been written")
    return RunError(f"{problem}; stopped: {kept}")


def matches_saved(saved: dict, cfg: Config) -> bool:
    """Whether a checkpoint's JSON config is `cfg`, the fields added to Config since it was written at their defaults
    (so that a new option, off by default, leaves older runs resumable)."""
    return from_dict(Config, saved) == cfg


def train(cfg: Config, out: pathlib.Path, resume: bool = False, force: bool = False) -> dict:
    """Run (or continue) the whole curriculum; returns the final summary. Raises RunError for user errors."""
    validate(cfg)
    robot = model.load(cfg.model)
    prepare_output(out, resume, force)
    mngr = checkpoint.manager(out / "checkpoints")
    meta_cfg = checkpoint.config_to_json(cfg)
    history, start = [], None
    if resume:
        step, meta = checkpoint.read_meta(mngr)
        if not matches_saved(meta["config"], cfg):
            raise RunError("--resume: the configuration differs from the checkpoint's; pass the same flags")
        history, start = meta["history"], (meta["task"], step)
    else:
        (out / "config.json").write_text(json.dumps(meta_cfg, indent=2))
    interrupt = Interrupt()
    logger = Logger(out, history)
    key = jax.random.PRNGKey(cfg.train.seed)
    global_epoch, agents, saved = 0, None, mngr.latest_step()
    started = time.perf_counter()
    tasks = {t: compose.make_task(cfg, robot, t) for t in (1, 2)}
    compiled = {}
    for t in (1, 2):  # the tasks with epochs left (a resume of a finished run compiles nothing)
        epochs_left = start is None or start[0] < t or (  # the checkpoint's global epoch against task t's last
            start[0] == t and start[1] < sum(tasks[u].epochs for u in range(1, t + 1)))
        if epochs_left:  # a task restored from the checkpoint needs no init
            compiled[t] = CompileAhead(tasks[t], with_init=start is None or start[0] != t, after=compiled.get(t - 1))
    if len(compiled) == 2:
        print("compiling both tasks' programs: task 1's first, then task 2's while task 1 trains", flush=True)
    try:
        for task_id in (1, 2):
            task = tasks[task_id]
            first_epoch = global_epoch
            k_task = jax.random.fold_in(key, task_id)
            if start is not None and start[0] > task_id:  # this task finished before the checkpoint
                global_epoch += task.epochs
                if start[0] == task_id + 1 and start[1] == global_epoch:
                    agents = checkpoint.restore(mngr, start[1], training.abstract_seeds(task, agents)).agent
                continue
            if task_id in compiled and not compiled[task_id].wait(interrupt, started):
                kept = (f"checkpoint {saved} holds the run so far; continue it with --resume" if saved is not None
                        else "no epoch had run, so nothing was owed")
                print(f"\n{interrupt.name} while compiling: stopped; {kept}", flush=True)
                return {"interrupted": True, "checkpoint": saved}
            if start is not None and start[0] == task_id:
                carry = checkpoint.restore(mngr, start[1], training.abstract_seeds(task, agents))
                print(f"resumed task {task_id} at epoch {int(np.asarray(carry.epoch)[0])} from checkpoint "
                      f"{start[1]}", flush=True)
                start = None
            else:
                carry = compiled[task_id].init_seeds(k_task, agents)
            done_epochs = int(np.asarray(carry.epoch)[0])
            global_epoch = first_epoch + done_epochs
            env_steps = sum(h["env_steps_delta"] for h in history)
            updates = sum(cfg.train.updates_per_epoch for _ in history) * cfg.train.seeds
            skipped = sum(float(np.sum(h["skipped_updates"])) for h in history)
            epoch_fn = compiled[task_id].get() if task_id in compiled else None
            durations = []  # this task's epochs in this process, for the ETA
            for epoch in range(done_epochs, task.epochs):
                t0 = time.perf_counter()
                carry, metrics = epoch_fn(carry)
                h = _to_host(metrics)
                dt = time.perf_counter() - t0
                durations.append(dt)
                global_epoch += 1
                delta = cfg.train.steps_per_epoch * cfg.train.num_envs * cfg.train.seeds
                env_steps += delta
                updates += cfg.train.updates_per_epoch * cfg.train.seeds
                skipped += float(np.sum(h["skipped_updates"]))
                h |= {"task": task_id, "epoch": epoch + 1, "env_steps": env_steps, "env_steps_delta": delta,
                      "seconds": dt, "wall_seconds": time.perf_counter() - started,  # since train() began
                      "device_peak_gib": device_peak_gib()}
                history.append(h)
                try:
                    logger.log(h)
                except OSError as e:
                    raise _stopped(f"could not write the metrics in {out}: {e.strerror or e}", out, saved) from None
                if epoch < 3 or (epoch + 1) % max(1, task.epochs // 50) == 0 or epoch + 1 == task.epochs:
                    eta = (task.epochs - epoch - 1) * float(np.median(durations[1:] or durations))
                    print(_progress(task, h, delta / dt, eta), flush=True)
                last = epoch + 1 == task.epochs
                failing = skipped > cfg.train.max_skipped_fraction * updates
                if last or failing or interrupt.requested or (epoch + 1) % cfg.train.checkpoint_every == 0:
                    try:
                        checkpoint.save(mngr, global_epoch, carry,
                                        {"task": task_id, "config": meta_cfg, "history": history})
                    except checkpoint.CheckpointError as e:
                        raise _stopped(str(e), out, saved) from None
                    saved = global_epoch
                if failing:
                    raise RunError(f"{skipped:.0f} of {updates} gradient updates were non-finite (more than "
                                   f"train.max_skipped_fraction={cfg.train.max_skipped_fraction}); stopped with a "
                                   f"checkpoint in {out / 'checkpoints'}")
                if interrupt.requested:
                    print(f"checkpoint {global_epoch} written; resume with:\n  "
                          f"{' '.join([sys.executable] + sys.argv)} --resume".replace(" --force", ""), flush=True)
                    return {"interrupted": True, "checkpoint": global_epoch}
            agents = carry.agent
    finally:
        interrupt.restore()
        mngr.close()
    solved = solve_times(cfg, history)
    made = figures(out, cfg, history, solved)
    summary = {"out": str(out), "env_steps": history[-1]["env_steps"],
               "wall_seconds": time.perf_counter() - started,  # since train() began (after a resume: since the resume)
               **{f"task{t}_{k}": final_rate(history, t, k) for t in (1, 2) for k in ("success_rate", "collision_rate")},
               **{f"task{t}_solved": solved[t] for t in (1, 2)},
               "figures": [str(p) for p in made], "checkpoint": global_epoch}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
