"""When a task counts as solved, from a run's history: episode-weighted rates over windows of epochs, each seed's
time to solve, summary.json's rates, and the run's figures."""

from __future__ import annotations

import pathlib

import numpy as np

from mjx_debris import plots, training
from mjx_debris.config import Config
from mjx_debris.run_folder import FIGURES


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
    demo = training.stage(cfg, task).demo_epochs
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
