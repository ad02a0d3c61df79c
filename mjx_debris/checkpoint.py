"""Checkpoints of the complete training state with orbax: networks, targets, optimizer states, both buffers,
PER book-keeping, environments, RNG keys, counters, plus the config and the metrics history as JSON.

orbax writes each step into a temporary directory and renames it when complete, so a process killed during a
write leaves the previous checkpoint readable.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import re

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable, or does not match the code's configuration."""


def _first_line(e: Exception, limit: int = 160) -> str:
    text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    return text if len(text) <= limit else text[:limit] + "..."


def manager(directory: pathlib.Path, keep: int = 3) -> ocp.CheckpointManager:
    return ocp.CheckpointManager(directory.resolve(),
                                 options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True))


def _nonempty(tree) -> dict:
    """The leaves of `tree` that hold data, keyed by position (orbax cannot store zero-size arrays)."""
    return {str(i): leaf for i, leaf in enumerate(jax.tree.leaves(tree)) if leaf.size > 0}


def _shapes(tree) -> dict:
    """Path -> shape of every leaf, stored with each checkpoint so that a layout change is named, not crashed on."""
    return {jax.tree_util.keystr(path): list(leaf.shape) for path, leaf in jax.tree_util.tree_leaves_with_path(tree)}


def _write_reason(e: Exception) -> str:
    """Why a write failed: the OS's words ("No space left on device") where the error carries an OS error code.

    orbax reports a full disk while writing arrays as tensorstore's ValueError ("... [os_error_code='28']"),
    elsewhere as OSError."""
    found = re.search(r"os_error_code='?(\d+)", str(e))
    code = e.errno if isinstance(e, OSError) else int(found[1]) if found else None
    return os.strerror(code) if code else _first_line(e)


def save(mngr: ocp.CheckpointManager, step: int, carry, meta: dict) -> None:
    """Write `carry` (any pytree of arrays) and `meta` (JSON) as checkpoint `step` and wait until it is complete.

    A failed write (e.g. a full disk) raises CheckpointError naming the checkpoint and the reason; the earlier
    checkpoints stay intact."""
    meta = meta | {"shapes": _shapes(carry)}
    try:
        mngr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(_nonempty(carry)),
                                                meta=ocp.args.JsonSave(meta)))
        mngr.wait_until_finished()
    except Exception as e:  # orbax raises several types for a failed write
        raise CheckpointError(f"could not write checkpoint {step} in {mngr.directory}: {_write_reason(e)}") from None


def read_meta(mngr: ocp.CheckpointManager, step: int | None = None) -> tuple[int, dict]:
    """The step number and JSON metadata of checkpoint `step` (latest if None)."""
    step = mngr.latest_step() if step is None else step
    if step is None:
        raise CheckpointError(f"no checkpoint in {mngr.directory}")
    try:
        meta = mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    except Exception as e:  # orbax raises many types for a damaged directory
        raise CheckpointError(f"checkpoint {step} in {mngr.directory} is unreadable: {_first_line(e)}") from None
    return step, meta


def restore(mngr: ocp.CheckpointManager, step: int, like):
    """Checkpoint `step`'s state, restored into the structure, shapes and dtypes of the pytree `like`."""
    _, meta = read_meta(mngr, step)
    stored, wanted = meta.get("shapes", {}), _shapes(like)
    differ = [f"{p}: stored {stored.get(p)}, expected {s}" for p, s in wanted.items() if stored.get(p) != s]
    if differ:
        raise CheckpointError(f"checkpoint {step} in {mngr.directory} does not match this configuration "
                              f"(observation layout or network sizes differ): {differ[0]}"
                              + (f" (and {len(differ) - 1} more)" if len(differ) > 1 else ""))
    leaves, treedef = jax.tree.flatten(like)
    try:
        stored = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(_nonempty(like))))["state"]
    except Exception as e:
        raise CheckpointError(f"checkpoint {step} in {mngr.directory} does not match this configuration "
                              f"(observation layout or network sizes differ, or the files are damaged): "
                              f"{_first_line(e)}") from None
    return jax.tree.unflatten(treedef, [stored.get(str(i), jnp.zeros(leaf.shape, leaf.dtype))
                                        for i, leaf in enumerate(leaves)])


def config_to_json(cfg) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(cfg)))
