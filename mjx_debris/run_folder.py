"""A run folder: what train.py writes there, and the checks that keep it from touching anything else."""

from __future__ import annotations

import pathlib
import shutil


class RunError(RuntimeError):
    """A problem the user must fix (bad config, existing output, failed run); printed as one line per problem."""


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
