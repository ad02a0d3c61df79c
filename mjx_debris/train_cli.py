"""Train the safe debris-capture policy: the full two-task curriculum.

    python train.py                      # 4 seeds: task 1 as in the paper, task 2 taught and through a safety filter
    python train.py --preset paper       # the paper's method alone (TD3, two critic pairs, PER): task 2 at 13-37%
    python train.py --preset smoke       # a few minutes on a 2-core CPU
    python train.py --num-envs 1024 --train.task1-episodes 10000 --train.task2-episodes 16000 \\
        --train.updates-per-epoch 2560 --out runs/big   # 4x the envs, episodes and updates: the same epochs
    python train.py --out runs/big --resume

Every config field is a flag, e.g. --td3.gamma 0.98 --env.k-o5 0.04; the preset gives their defaults.
"""

import dataclasses
import json
import os
import pathlib
import sys
from typing import Annotated, Literal

import mjx_debris  # (first: the XLA CPU flag before JAX starts)
import tyro

from mjx_debris import cli
from mjx_debris import config as config_lib
from mjx_debris.checkpoint import CheckpointError
from mjx_debris.compile_ahead import compiling
from mjx_debris.model import ModelError
from mjx_debris.run import RunError, train, validate

Preset = Literal[tuple(config_lib.PRESETS)]  # --preset's choices: the presets' names


@dataclasses.dataclass(frozen=True)
class TrainArgs:
    """What train.py does: the run folder, and the config (a preset, and any of its fields replaced)."""

    # shielded: the default, the paper's task 1 and a taught, shielded task 2; paper: the paper's method alone;
    # behind: that on the first, harder task-2 scenes; smoke: minutes on a CPU; guided and shielded-behind: the
    # guided recipes on the behind scenes (README, "Presets")
    preset: Preset = config_lib.DEFAULT_PRESET
    out: pathlib.Path = pathlib.Path("runs/default")  # the run folder: checkpoints, metrics, figures
    resume: bool = False  # continue the run in --out from its latest checkpoint
    force: bool = False  # replace the run in --out (only what train.py wrote there; other files stay)
    config: Annotated[config_lib.Config, tyro.conf.arg(name="")] = config_lib.PRESETS[config_lib.DEFAULT_PRESET]


def preset_named(argv: list[str]) -> str:
    """The --preset of argv (its value picks the defaults that the other flags replace)."""
    name = config_lib.DEFAULT_PRESET
    for i, arg in enumerate(argv):
        if arg == "--preset" and i + 1 < len(argv):
            name = argv[i + 1]
        elif arg.startswith("--preset="):
            name = arg.split("=", 1)[1]
    if name not in config_lib.PRESETS:
        raise RunError(f"--preset {name!r}: unknown preset; choose one of {', '.join(config_lib.PRESETS)}")
    return name


def parse(argv: list[str]) -> TrainArgs:
    """argv -> TrainArgs, a custom MJCF made absolute (the run folder is read from any directory later)."""
    name = preset_named(argv)
    args = cli.parse(TrainArgs, argv, "train.py", __doc__,
                     default=TrainArgs(preset=name, config=config_lib.PRESETS[name]))
    if args.config.model.mjcf:
        model = dataclasses.replace(args.config.model, mjcf=str(pathlib.Path(args.config.model.mjcf).resolve()))
        args = dataclasses.replace(args, config=dataclasses.replace(args.config, model=model))
    return args


def main(argv=None):
    try:
        args = parse(sys.argv[1:] if argv is None else argv)
        validate(args.config)  # a bad config fails before the compilation cache is switched on
        mjx_debris.use_compilation_cache()
        summary = train(args.config, args.out, resume=args.resume, force=args.force)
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
