"""The paper's figures from the metrics history: capture reward per episode for each seed with the mean in
black (Figs. 4-5, one per task) and task-2 success percentage per E_p interval (Fig. 6); and, not in the paper,
each seed's success rate against wall-clock time with the bars of a solved task."""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _empty(ax, message: str) -> None:
    """The figure's empty state, said in its middle."""
    ax.text(0.5, 0.5, message, transform=ax.transAxes, ha="center", va="center", fontsize=12, color="grey")


def _series(history: list[dict], task: int, key: str):
    rows = [h for h in history if h["task"] == task]
    if not rows:
        return None, None
    episodes = np.cumsum([np.asarray(h["episodes"], float) for h in rows], axis=0)  # (epochs, seeds)
    values = np.array([h[key] for h in rows], float)
    has = np.array([h["episodes"] for h in rows]) > 0
    return episodes, np.where(has, values, np.nan)


def reward_figure(history: list[dict], task: int, path: pathlib.Path) -> pathlib.Path | None:
    """Capture return per episode (mean over the episodes that ended in each epoch) against the seed's episodes
    so far, all its envs together (the paper's x axis, one env there)."""
    x, y = _series(history, task, "return_c")
    if x is None:
        return None
    fig, ax = plt.subplots(figsize=(7, 4))
    for s in range(y.shape[1]):
        ok = ~np.isnan(y[:, s])
        ax.plot(x[ok, s], y[ok, s], lw=1, alpha=0.6, label=f"seed {s}")
    ended = np.isfinite(y).any(axis=1)  # epochs in which some seed finished an episode
    ax.plot(x.mean(axis=1)[ended], np.nanmean(y[ended], axis=1), color="black", lw=2, label="mean")
    if not ended.any():
        _empty(ax, f"no task-{task} episode has ended yet")
    ax.set_xlabel("episodes (per seed, all its envs)")
    ax.set_ylabel("capture reward per episode")
    ax.set_title(f"Task {task} capture reward")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def success_figure(history: list[dict], episodes_per_interval: int, path: pathlib.Path) -> pathlib.Path | None:
    """Task-2 success percentage per PER ranking interval (Fig. 6): consecutive epochs grouped until each group
    has ended at least E_p episodes per seed (a ranking takes the episodes of at least one epoch)."""
    rows = [h for h in history if h["task"] == 2]
    if not rows:
        return None
    seeds = len(rows[0]["episodes"])
    done = np.array([h["episodes"] for h in rows], float).sum(axis=1)
    wins = np.array([np.nan_to_num(np.asarray(h["success_rate"], float)) * np.asarray(h["episodes"])
                     for h in rows]).sum(axis=1)
    edges, pct, start, pending = [0.0], [], 0, 0.0
    for i, n in enumerate(done / seeds):
        pending += n
        if pending >= episodes_per_interval or i == len(rows) - 1:
            edges.append(edges[-1] + pending)
            pct.append(100 * wins[start:i + 1].sum() / max(done[start:i + 1].sum(), 1))
            start, pending = i + 1, 0.0
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.bar(edges[:-1], pct, width=np.diff(edges), align="edge", color="tab:green", edgecolor="white")
    ax.set_xlabel(f"task-2 episodes per seed (bars: ranking intervals of >= E_p = {episodes_per_interval})")
    ax.set_ylabel("successful episodes (%)")
    ax.set_ylim(0, 100)
    if not wins.sum():
        _empty(ax, f"no task-2 episode succeeded in {done.sum():.0f}")
    ax.text(0.01, 0.97, f"all seeds, all intervals: {100 * wins.sum() / max(done.sum(), 1):.1f}% of "
            f"{done.sum():.0f} episodes", transform=ax.transAxes, va="top")
    ax.set_title("Task 2 success percentage with PER")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def solved_figure(panels: list[dict], success_bar: float, collision_bar: float, path: pathlib.Path) -> pathlib.Path:
    """One panel per task: each seed's success rate (solid) and, in task 2, debris-collision rate (dashed) over the
    episodes of the last epochs, against wall-clock seconds since the start, the bars as grey lines and a dot where
    a seed was solved. panels: {"task", "wall_seconds" (epochs,), "success", "collisions" (epochs, seeds) or None,
    "solved" (`solved.time_to_solve`'s dict), "window"}."""
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        t = np.asarray(panel["wall_seconds"], float)
        for s in range(panel["success"].shape[1]):
            ok = np.isfinite(panel["success"][:, s])
            line, = ax.plot(t[ok], panel["success"][ok, s], lw=1.2, marker=".", ms=3, label=f"seed {s}")
            if panel["collisions"] is not None:
                ok = np.isfinite(panel["collisions"][:, s])
                ax.plot(t[ok], panel["collisions"][ok, s], lw=1, ls="--", marker=".", ms=3, color=line.get_color())
            solved = panel["solved"]["seeds"][s]
            if solved is not None:
                ax.plot([solved["wall_seconds"]], [success_bar], "o", color=line.get_color())
        ax.axhline(success_bar, color="grey", lw=0.8, label=f"solved: success >= {success_bar:.0%}")
        if panel["collisions"] is not None:
            ax.axhline(collision_bar, color="grey", lw=0.8, ls="--", label=f"and collisions <= {collision_bar:.0%}")
        if any(s is not None for s in panel["solved"]["seeds"]):
            ax.plot([], [], "o", color="grey", label="a seed solved")
        every = panel["solved"]["all_seeds_wall_seconds"]
        dashed = " (dashed: debris collisions)" if panel["collisions"] is not None else ""
        status = "not every seed solved" if every is None else f"every seed solved at {every:.0f} s"
        ax.set_title(f"Task {panel['task']}{dashed}: {status}")
        ax.set_xlabel("wall-clock seconds since the start")
        rates = "rate (solid: success)" if panel["collisions"] is not None else "success rate"
        ax.set_ylabel(f"{rates}, last {panel['window']} epochs' episodes")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
