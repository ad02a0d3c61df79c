"""Per-seed tables of a run's metrics.csv: the learning numbers of research/NOTEBOOK.md's end-to-end runs.

Usage: mjx-debris-seed-table (or python -m mjx_debris.seed_table) METRICS_CSV [--task 1] [--epochs 10 20 30 40 50] [--keys success_rate ...]
       python -m mjx_debris.seed_table METRICS_CSV --task 2 --window 25
       python -m mjx_debris.seed_table METRICS_CSV --task 2 --spans 3-42 43-157 133-157
       python -m mjx_debris.seed_table METRICS_CSV --figures DIR

Prints, for the chosen epochs of the task (default: those in which every seed ended episodes, as task 1's
synchronous episodes do), one table per key with a column per seed; with --window N instead the rates over each
N epochs in turn, weighted by the episodes that ended in them (task 2's episodes end at any epoch), or with --spans
over each given span of epochs; then `solved.time_to_solve` of the task as JSON (the first epoch whose last 10 epochs'
episodes reached the bars, per seed; the planner's demonstration epochs do not count, read from the config.json
beside metrics.csv, else from --preset's config, by default train.py's default, `shielded`).
With --figures DIR also train.py's PNGs of the run (`solved.figures`), drawn from metrics.csv alone: for a run of
which only metrics.csv came back from a device (E_p from the config.json beside it, else --preset's).
Reads metrics.csv (one row per epoch and seed, written by train.py); nothing is run, so no ceiling applies.
"""

import argparse
import csv
import json
import pathlib

import numpy as np

from mjx_debris import config
from mjx_debris.solved import episode_rate, figures, solve_times

PER_SEED = ("episodes", "success_rate", "collision_rate", "return_c", "action_at_bound", "distance", "capture_q")


def history_from_csv(path: str) -> list[dict]:
    """metrics.csv back into train.py's history: one dict per epoch, per-seed lists for the PER_SEED fields."""
    epochs: dict[tuple[int, int], dict] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            key = (int(row["task"]), int(row["epoch"]))
            h = epochs.setdefault(key, {"task": key[0], "epoch": key[1], "wall_seconds": float(row["wall_seconds"]),
                                        **{k: [] for k in PER_SEED if k in row}})
            for k in PER_SEED:
                if k in row:
                    h[k].append(float(row[k] or "nan"))  # empty where an epoch ended no episode
    return list(epochs.values())


def pooled(rows: dict[int, dict], key: str, spans: list[tuple[int, int]]) -> list[tuple[int, int, np.ndarray,
                                                                                     np.ndarray, float]]:
    """(first epoch, last epoch, episodes per seed, `solved.episode_rate` of key per seed (NaN where none ended), the
    same over all seeds) over the epochs first..last of each span."""
    out = []
    for first, last in spans:
        chunk = [rows[e] for e in sorted(rows) if first <= e <= last]
        seeds = len(chunk[0]["episodes"])
        rates = [episode_rate(chunk, key, seed) for seed in range(seeds)] + [episode_rate(chunk, key)]
        rates = [np.nan if r is None else r for r in rates]
        out.append((first, last, np.array([h["episodes"] for h in chunk], float).sum(0), np.array(rates[:-1]),
                    rates[-1]))
    return out


def windowed(rows: dict[int, dict], key: str, window: int) -> list[tuple[int, int, np.ndarray, np.ndarray, float]]:
    """`pooled` over each `window` epochs in turn."""
    epochs = sorted(rows)
    return pooled(rows, key, [(epochs[i], epochs[min(i + window, len(epochs)) - 1])
                              for i in range(0, len(epochs), window)])


def span(text: str) -> tuple[int, int]:
    first, _, last = text.partition("-")
    if not (first.isdigit() and last.isdigit() and 0 < int(first) <= int(last)):
        raise argparse.ArgumentTypeError(f"{text!r}: must be FIRST-LAST, epochs with 1 <= FIRST <= LAST")
    return int(first), int(last)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("metrics_csv")
    p.add_argument("--task", type=int, default=1, choices=(1, 2))
    p.add_argument("--epochs", type=int, nargs="+")
    p.add_argument("--keys", nargs="+", default=["success_rate", "action_at_bound", "distance"], choices=PER_SEED)
    pooling = p.add_mutually_exclusive_group()
    pooling.add_argument("--window", type=int, help="rates over each N epochs, weighted by their episodes")
    pooling.add_argument("--spans", type=span, nargs="+", metavar="FIRST-LAST",
                   help="rates over each span of epochs, weighted by their episodes (e.g. the demo epochs 3-42)")
    p.add_argument("--figures", type=pathlib.Path, help="also draw train.py's PNGs of the run into this folder")
    p.add_argument("--preset", default=config.DEFAULT_PRESET, choices=sorted(config.PRESETS),
                   help="the run's preset, for its demonstration epochs, where no config.json lies beside the csv")
    a = p.parse_args(argv)
    if a.window is not None and a.window < 1:
        raise SystemExit(f"seed_table: --window {a.window}: must be at least 1 epoch")
    history = history_from_csv(a.metrics_csv)
    rows = {h["epoch"]: h for h in history if h["task"] == a.task}
    if not rows:
        raise SystemExit(f"seed_table: {a.metrics_csv} holds no task-{a.task} epoch")
    chosen = a.epochs or [e for e, h in rows.items() if all(n > 0 for n in h["episodes"])]
    missing = [e for e in chosen if e not in rows]
    missing += [last for _, last in a.spans or () if last not in rows]
    if missing:
        raise SystemExit(f"seed_table: task {a.task} has no epoch {missing[0]} (it has 1-{max(rows)})")
    seeds = len(next(iter(rows.values()))["episodes"])
    columns = " | ".join(f"seed {s}" for s in range(seeds))
    for key in a.keys:
        if a.window or a.spans:
            per = f"per {a.window} epochs" if a.window else "per span of epochs"
            print(f"\n{key}, task {a.task}, {per} (episodes)\n| epochs | wall s at the end | {columns} "
                  f"| all seeds |\n|---|---|" + "---|" * (seeds + 1))
            spans = windowed(rows, key, a.window) if a.window else pooled(rows, key, a.spans)
            for first, last, n, v, all_seeds in spans:
                print(f"| {first}-{last} | {rows[last]['wall_seconds']:.1f} | "
                      + " | ".join(f"{x:.3f} ({m:.0f})" for x, m in zip(v, n)) + f" | {all_seeds:.3f} |")
            continue
        print(f"\n{key}, task {a.task}\n| epoch | wall s | {columns} |\n|---|---|" + "---|" * seeds)
        for e in chosen:
            values = np.asarray(rows[e][key], float)
            print(f"| {e} | {rows[e]['wall_seconds']:.1f} | " + " | ".join(f"{v:.2f}" for v in values) + " |")
    saved = pathlib.Path(a.metrics_csv).with_name("config.json")  # the run's, for its demonstration epochs
    cfg = (config.from_dict(config.Config, json.loads(saved.read_text())) if saved.exists()
           else config.PRESETS[a.preset])
    solved = solve_times(cfg, history)
    print(json.dumps({"task": a.task, **solved[a.task]}))
    if a.figures:
        a.figures.mkdir(parents=True, exist_ok=True)
        for path in figures(a.figures, cfg, history, solved):
            print(f"figure: {path}")


if __name__ == "__main__":
    main()
