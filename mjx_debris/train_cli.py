"""Train the safe debris-capture policy: the full two-task curriculum on the embedded default config.

    python train.py                      # the paper's curriculum (4 seeds), outputs in runs/default
    python train.py --preset smoke       # a few minutes on a 2-core CPU
    python train.py --preset guided      # task 2 taught by the detour planner: ~76% captured, not the paper's
    python train.py --preset shielded    # the debris in front of the arm, a safety filter in the loop: ~90% / 1%
    python train.py --num-envs 1024 --train.task1-episodes 6000 --train.task2-episodes 1600 \\
        --train.updates-per-epoch 2560 --out runs/big   # 4x the envs, episodes and updates: the same epochs
    python train.py --out runs/big --resume
    python train.py --help               # every config field, e.g. --td3.gamma 0.98 --env.k-o5 0.04
"""

import argparse
import dataclasses
import json
import os
import pathlib
import sys

import mjx_debris  # (first: the XLA CPU flag before JAX starts)
import tyro

from mjx_debris import config
from mjx_debris.checkpoint import CheckpointError
from mjx_debris.model import ModelError
from mjx_debris.run import RunError, compiling, train, validate


def parse(argv):
    p = argparse.ArgumentParser(prog="train.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                add_help=False)
    p.add_argument("--preset", default="paper")
    p.add_argument("--out", default="runs/default")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint")
    p.add_argument("--force", action="store_true",
                   help="replace the run in --out (only what train.py wrote there; other files stay)")
    p.add_argument("--num-envs", type=int)
    p.add_argument("--seeds", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--alpha-c", type=float)
    p.add_argument("--alpha-o", type=float)
    flat, rest = p.parse_known_args(argv)
    if flat.preset not in config.PRESETS:
        raise RunError(f"--preset {flat.preset!r}: unknown preset; choose one of {sorted(config.PRESETS)}")
    if "-h" in rest or "--help" in rest:
        print(__doc__)
        p.print_help()
        print("\nEvery config field (nested, from tyro):")
    cfg = tyro.cli(config.Config, default=config.PRESETS[flat.preset], args=rest, prog="train.py")
    train_over = {k: v for k, v in (("num_envs", flat.num_envs), ("seeds", flat.seeds),
                                    ("batch_size", flat.batch_size)) if v is not None}
    td3_over = {k: v for k, v in (("alpha_c", flat.alpha_c), ("alpha_o", flat.alpha_o)) if v is not None}
    model_over = {"mjcf": str(pathlib.Path(cfg.model.mjcf).resolve())} if cfg.model.mjcf else {}  # any cwd later
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **train_over),
                              td3=dataclasses.replace(cfg.td3, **td3_over),
                              model=dataclasses.replace(cfg.model, **model_over))
    return cfg, flat


def main(argv=None):
    try:
        cfg, flat = parse(sys.argv[1:] if argv is None else argv)
        validate(cfg)  # a bad config fails before the compilation cache is switched on
        mjx_debris.use_compilation_cache()
        summary = train(cfg, pathlib.Path(flat.out), resume=flat.resume, force=flat.force)
    except (RunError, ModelError, CheckpointError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a second Ctrl-C
        print("interrupted; nothing written since the last checkpoint", file=sys.stderr)
        return 130
    print(json.dumps(summary))
    return 0


def entry():
    """`python train.py` and the mjx-debris-train command."""
    code = main()
    if compiling():  # task 2 still compiling after a Ctrl-C or an error in task 1: leave without the teardown
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry()
