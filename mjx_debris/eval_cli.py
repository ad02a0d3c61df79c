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

import argparse
import json
import os
import pathlib
import sys

import mjx_debris  # (first: the XLA CPU flag before JAX starts)


def default_report(run_dir: pathlib.Path, report: dict) -> pathlib.Path:
    """RUN_DIR/eval_SCENARIO.json, with _shield for a shielded policy and _noiseSTD for a noisy one, so that evals
    of one run with other settings do not overwrite each other."""
    shield = "_shield" if report["shield"] else ""
    noise = f"_noise{report['noise']:g}" if report["noise"] else ""
    return run_dir / f"eval_{report['scenario']}{shield}{noise}.json"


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

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", type=pathlib.Path, help="a run directory written by train.py (or its checkpoints/)")
    p.add_argument("--step", type=int, help="checkpoint step (default: latest)")
    p.add_argument("--episodes", type=int, default=64, help="episodes per seed")
    p.add_argument("--task", type=int, choices=(1, 2))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", default="train", choices=evaluate.SCENARIOS)
    p.add_argument("--noise", type=float, default=0.0,
                   help="std of the exploration noise on every action, as in training (default 0: mu(s) itself)")
    p.add_argument("--shield", action="store_true",
                   help="task 2: every action through planner.shield, the planner's barrier on the box (env.shield; "
                        "on where the checkpoint's config has it)")
    p.add_argument("--report", type=pathlib.Path,
                   help="JSON report path (default: CHECKPOINT/eval_SCENARIO.json; eval_SCENARIO_shield.json shielded)")
    p.add_argument("--video", type=pathlib.Path, help="render evaluated episodes of seed 0 to this MP4")
    p.add_argument("--video-episodes", type=int, default=1, help="how many episodes --video shows (default 1)")
    a = p.parse_args(argv)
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
    out = a.report or default_report(run_dir, report)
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
