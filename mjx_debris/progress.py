"""What a run reports while it trains: metrics.jsonl, metrics.csv and TensorBoard, and the epoch's progress line."""

from __future__ import annotations

import csv
import json
import pathlib

import jax
import numpy as np


def seed_mean(values) -> float:
    """Mean over seeds of one metric, ignoring NaN (a seed that ended no episode); NaN where all are."""
    v = np.asarray(values, float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def to_host(metrics: dict) -> dict:
    """An epoch's metrics from the device as Python lists (per seed)."""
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


def device_peak_gib() -> float | None:
    """Peak bytes the first local device's allocator has held, in GiB; None where it does not say (CPU)."""
    peak = (jax.local_devices()[0].memory_stats() or {}).get("peak_bytes_in_use")
    return None if peak is None else peak / 2**30


def clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else \
        f"{seconds // 60}:{seconds % 60:02d}"


def _rate(value: float, width: int, spec: str) -> str:
    """A per-episode metric, or '-' in an epoch where no episode ended."""
    return format(value, spec).rjust(width) if np.isfinite(value) else "-".rjust(width)


def epoch_line(epochs: int, h: dict, rate: float, eta_s: float) -> str:
    """One epoch's progress line (of a task of `epochs` epochs): times, env steps and the seeds' mean rates."""
    memory = "" if h["device_peak_gib"] is None else f" | peak {h['device_peak_gib']:.1f} GiB"
    return (f"task {h['task']} epoch {h['epoch']:>5}/{epochs} | {clock(h['wall_seconds'])} elapsed, "
            f"ETA {clock(eta_s)} | env steps {h['env_steps']:>11,} | {rate:>9,.0f} steps/s | "
            f"success {_rate(seed_mean(h['success_rate']), 4, '.2f')} | "
            f"collision {_rate(seed_mean(h['collision_rate']), 4, '.2f')} | "
            f"return_c {_rate(seed_mean(h['return_c']), 8, '8.2f')} | "
            f"return_o {_rate(seed_mean(h['return_o']), 7, '7.2f')}{memory}")
