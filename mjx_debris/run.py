"""The host side of training: the curriculum's loop between jit-compiled epochs, checkpoints, resume and the summary.

Everything between two jit-compiled epochs happens here; nothing here runs inside an epoch. The run folder, the
progress and metrics files, the solved criterion and the background compiles have their own modules.
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

import jax
import numpy as np

from mjx_debris import checkpoint, compose, evaluate, model, sharding, training
from mjx_debris.compile_ahead import CompileAhead, CompileEvaluation, Interrupt
from mjx_debris.config import Config, from_dict
from mjx_debris.progress import Logger, device_peak_gib, epoch_line, to_host
from mjx_debris.run_folder import RunError, prepare_output
from mjx_debris.solved import figures, final_rate, solve_times


def validate(cfg: Config) -> None:
    bad = cfg.problems() + sharding.problems(cfg.train.num_envs, sharding.make_mesh())
    if bad:
        raise RunError("invalid configuration:\n  " + "\n  ".join(bad))


def _stopped(problem: str, out: pathlib.Path, saved: int | None) -> RunError:
    """A failed write (a full disk, a lost mount) as one line: what failed and which checkpoint is intact."""
    kept = (f"checkpoint {saved} in {out / 'checkpoints'} is intact; free space, then continue with --resume"
            if saved is not None else "no checkpoint had been written")
    return RunError(f"{problem}; stopped: {kept}")


def matches_saved(saved: dict, cfg: Config) -> bool:
    """Whether a checkpoint's JSON config is `cfg`, the fields added to Config since it was written at their defaults
    (so that a new option, off by default, leaves older runs resumable)."""
    return from_dict(Config, saved) == cfg


def final_evaluation(cfg: Config, out: pathlib.Path, step: int, evaluation: CompileEvaluation | None,
                     started: float) -> dict | None:
    """eval.py's report of checkpoint `step`, the deterministic policy over cfg.train.final_eval_episodes a seed,
    written where eval.py writes it, through the program `evaluation` compiled; a resume of a finished run reads it
    back. Its overall success and collision rates, or None where none is asked for or a signal stops the wait."""
    episodes = cfg.train.final_eval_episodes
    if not episodes:
        return None
    path = evaluate.report_path(out, {"scenario": "train", "shield": cfg.env.shield, "noise": 0.0})
    report = json.loads(path.read_text()) if path.exists() else {}
    if report.get("step") != step or report["overall"]["episodes"] != episodes * cfg.train.seeds:
        interrupt = Interrupt()
        try:
            if evaluation is not None and not evaluation.wait(interrupt, started):
                print(f"\n{interrupt.name}: final evaluation skipped; run: python eval.py {out}", flush=True)
                return None
        finally:
            interrupt.restore()
        report = evaluate.evaluate(out, episodes, program=evaluation.get() if evaluation is not None else None)
        path.write_text(json.dumps(report, indent=2))
    o = report["overall"]
    print(f"final policy, deterministic, {episodes} episodes a seed: success {o['success_rate']:.3f}, collisions "
          f"{o['collision_rate']:.3f} ({path})", flush=True)
    return {"success_rate": o["success_rate"], "collision_rate": o["collision_rate"], "episodes": o["episodes"],
            "report": path.name}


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
    evaluation = None
    if compiled and cfg.train.final_eval_episodes:  # while task 2 trains (it has epochs left if any task has)
        evaluation = CompileEvaluation(lambda carry_like: evaluate.lowered_rollout(
            evaluate.eval_env(cfg, 2)[2], carry_like.agent, cfg.train.final_eval_episodes), after=compiled[2])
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
                h = to_host(metrics)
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
                    print(epoch_line(task.epochs, h, delta / dt, eta), flush=True)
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
    final = final_evaluation(cfg, out, global_epoch, evaluation, started)
    solved = solve_times(cfg, history)
    made = figures(out, cfg, history, solved)
    summary = {"out": str(out), "env_steps": history[-1]["env_steps"],
               "wall_seconds": time.perf_counter() - started,  # since train() began (after a resume: since the resume)
               **{f"task{t}_{k}": final_rate(history, t, k) for t in (1, 2) for k in ("success_rate", "collision_rate")},
               **{f"task{t}_solved": solved[t] for t in (1, 2)},
               "final_eval": final, "figures": [str(p) for p in made], "checkpoint": global_epoch}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
