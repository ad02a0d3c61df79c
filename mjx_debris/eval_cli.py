"""Measure a saved policy: success, collision and tracking statistics, a JSON report and optionally a video.

    python eval.py runs/default                       # latest checkpoint of a run, its task
    python eval.py runs/default --episodes 256 --scenario heavy_base
    python eval.py runs/default --noise 0.1           # the policy with training's exploration noise
    python eval.py runs/default --shield              # task 2: actions through planner.shield (env.shield)
    python eval.py runs/default --video out.mp4       # also renders seed 0's first episode
    python eval.py runs/default --video out.mp4 --video-episodes 4

The last stdout line is one JSON object with success_rate, collision_rate, mean_final_distance, episodes.
--video uses MuJoCo's renderer with MUJOCO_GL (egl where unset; osmesa also works without a screen) and writes
an MP4, or a PNG strip of frames (out.png) where imageio has no ffmpeg. Where no renderer can be created it
stops before evaluating, with a one-line error and exit status 2.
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

Scenario = Literal["train", "far_targets", "light_base", "heavy_base", "steep_obstacle"]  # evaluate.SCENARIOS


@dataclasses.dataclass(frozen=True)
class EvalArgs:
    """What eval.py measures: which checkpoint, how many episodes, under which scenario."""

    # a run directory written by train.py (or its checkpoints/)
    checkpoint: Annotated[pathlib.Path, tyro.conf.Positional, tyro.conf.arg(metavar="RUN_DIR")]
    step: int | None = None  # checkpoint step; None: the latest
    episodes: int = 64  # episodes per seed
    task: Literal[1, 2] | None = None  # the task whose env the policy runs in; None: the checkpoint's
    seed: int = 0  # PRNG seed of the evaluation's starts and scenes
    scenario: Scenario = "train"  # the training distribution, or one the policy was not trained on (docs/evaluation.md)
    noise: float = 0.0  # std of the exploration noise on every action, as in training (0: mu(s) itself)
    # task 2: every action through planner.shield, the planner's barrier on the box (env.shield; on where the
    # checkpoint's config has it)
    shield: bool = False
    report: pathlib.Path | None = None  # JSON report path; None: RUN_DIR/eval_SCENARIO.json (_shield, _noiseSTD)
    video: pathlib.Path | None = None  # render evaluated episodes of seed 0 to this MP4
    video_episodes: int = 1  # how many episodes --video shows


def table(report: dict) -> str:
    """The report's statistics, one row per seed and overall, each column as wide as its name."""
    keys = [k for k in report["overall"] if k != "episodes"]
    rows = [("seed " + str(i), p) for i, p in enumerate(report["per_seed"])] + [("overall", report["overall"])]
    lines = [f"task {report['task']}, scenario {report['scenario']}, checkpoint step {report['step']}, "
             f"{report['overall']['episodes']} episodes"]
    widths = [max(len(k), 10) for k in keys]
    lines.append(f"{'':>8} " + " ".join(f"{k:>{w}}" for k, w in zip(keys, widths)))
    for name, p in rows:
        lines.append(f"{name:>8} " + " ".join(f"{'-' if p[k] is None else format(p[k], '.4g'):>{w}}"
                                              for k, w in zip(keys, widths)))
    return "\n".join(lines)


def main(argv=None):
    from mjx_debris import video

    args = sys.argv[1:] if argv is None else argv
    if any(x == "--video" or x.startswith("--video=") for x in args):
        try:
            video.import_mujoco()  # before anything imports mujoco, so that MUJOCO_GL=egl where unset takes effect
        except video.NoRenderer as e:
            print(f"error: --video: {e}", file=sys.stderr)
            return 2
    from mjx_debris import evaluate

    try:
        a = cli.parse(EvalArgs, args, "eval.py", __doc__)
    except cli.CommandLineError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if a.video:
        try:
            video.check_renderer()  # fail before the evaluation, not after it
        except video.NoRenderer as e:
            print(f"error: --video: {e}", file=sys.stderr)
            return 2
    mjx_debris.use_compilation_cache()
    try:
        report = evaluate.evaluate(a.checkpoint, a.episodes, a.task, a.seed, a.scenario, a.step, a.video,
                                   a.video_episodes, a.noise, a.shield)
    except (evaluate.EvalError, video.NoRenderer) as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(2)  # after a failed restore, orbax's worker threads print tracebacks during a normal shutdown
    print(table(report))
    run_dir = a.checkpoint.parent if a.checkpoint.name == "checkpoints" else a.checkpoint
    out = a.report or evaluate.report_path(run_dir, report)
    out.write_text(json.dumps(report, indent=2))
    print(f"report: {out}")
    if "video" in report:
        print(f"video: {report['video']}")
    o = report["overall"]
    print(json.dumps({"success_rate": o["success_rate"], "collision_rate": o["collision_rate"],
                      "mean_final_distance": o["mean_final_distance"], "episodes": o["episodes"],
                      "task": report["task"], "scenario": report["scenario"], "noise": report["noise"],
                      "shield": report["shield"],
                      "report": str(out)}))
    return 0


def entry():
    """`python eval.py` and the mjx-debris-eval command."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
