"""Which device ops one piece of the agent step spends its time in, by the Python source line each op came from.

Usage: python -m benchmarks.kernel_profile [--batch 64] [--task 1|2] [--integrator rk4|euler] [--piece NAME]
       [--updates 50] [--calls 3] [--top 30]
The piece (one of benchmarks.step_anatomy's at batch `--batch`, "control period" by default; one of
benchmarks.learner_throughput's at minibatch `--batch`, `--updates` updates a call; or "epoch": the donating epoch
function of `python train.py`'s default config for task `--task`, each call from the carry the last one returned,
`--batch` and `--integrator` unused) is compiled, run once, then run `--calls` times under jax.profiler. The device
time of every op of its XLA module (GPU kernels; on a CPU the thunks) is summed by the innermost mjx_debris (or
benchmarks) line of the stack that the op's HLO metadata names (a fusion carries its root's; JAX records no frames
inside MJX, so all of mjx.step is the line that calls it) and op kind. Prints its progress, the top lines, the
totals per source file and per op kind, the ops per call and their summed time against the call's wall time (the
difference: launch gaps and host work); last, one JSON line.
"""

import argparse
import collections
import glob
import gzip
import json
import re
import tempfile
import time

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax

from benchmarks import epoch_profile, learner_throughput, step_anatomy
from benchmarks.common import device_name, device_turn
from mjx_debris import compose
from mjx_debris import config as config_lib
from mjx_debris import controller as C
from mjx_debris import env as E
from mjx_debris import model

INSTRUCTION = re.compile(r"^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=\s*(.*)$")


def stack_frames(hlo_text: str) -> dict[int, list[str]]:
    """{stack frame id: ["dir/file.py:line function", ...] innermost first} from the FileNames, FunctionNames,
    FileLocations and StackFrames tables of an HLO module's text (a frame's printed parent_frame_id is one more
    than its parent's id; 1 means none)."""
    def table(name):
        start = hlo_text.find(f"\n{name}\n")
        return hlo_text[start:hlo_text.find("\n\n", start + 1)] if start >= 0 else ""

    files = dict(re.findall(r'^(\d+) "([^"]*)"', table("FileNames"), re.M))
    functions = dict(re.findall(r'^(\d+) "([^"]*)"', table("FunctionNames"), re.M))
    locations = {i: f"{'/'.join(files[f].split('/')[-2:])}:{line} {functions[fn]}" for i, f, fn, line in
                 re.findall(r"^(\d+) \{file_name_id=(\d+) function_name_id=(\d+) line=(\d+)", table("FileLocations"),
                            re.M)}
    parents = {int(i): (loc, int(parent) - 1) for i, loc, parent in
               re.findall(r"^(\d+) \{file_location_id=(\d+) parent_frame_id=(\d+)", table("StackFrames"), re.M)}
    stacks = {}
    for frame in parents:
        stack, at = [], frame
        while at in parents and len(stack) < 64:
            location, parent = parents[at]
            stack.append(locations[location])
            at = parent if parent != at else 0
        stacks[frame] = stack
    return stacks


def op_origins(hlo_text: str) -> dict[str, tuple[str, str]]:
    """{HLO instruction name: (its innermost mjx_debris frame, op kind)} of an optimized HLO module's text ("?"
    where its metadata names none)."""
    stacks = stack_frames(hlo_text)
    origins = {}
    for line in hlo_text.splitlines():
        match = INSTRUCTION.match(line)
        if not match:
            continue
        name, rest = match.groups()
        target = re.search(r'custom_call_target="([^"]+)"', rest)
        fusion = re.search(r"\bkind=(k\w+)", rest)
        opcode = re.search(r"[\]}\)]\s+([a-z][\w\-]*)\(", rest)
        kind = (f"custom-call {target.group(1)}" if target else f"fusion {fusion.group(1)}" if fusion
                else opcode.group(1) if opcode else "?")
        frame = re.search(r"stack_frame_id=(\d+)", rest)
        stack = stacks.get(int(frame.group(1)), []) if frame else []
        ours = next((f for f in stack if f.startswith(("mjx_debris/", "benchmarks/"))), "?")
        origins[name] = (ours, kind)
    return origins


def op_events(trace_dir: str, module: str) -> list[tuple[str, float]]:
    """(HLO op, duration in us) of every op event of `module` in the perfetto trace under trace_dir: those on the
    device's lanes if any carry HLO ops (a GPU's kernels), else the host's (a CPU's thunks)."""
    path = glob.glob(f"{trace_dir}/**/perfetto_trace.json.gz", recursive=True)[0]
    trace = json.load(gzip.open(path))
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    process = {e["pid"]: e["args"].get("name", "") for e in events
               if e.get("ph") == "M" and e.get("name") == "process_name"}
    ops = [e for e in events if e.get("ph") == "X" and module in str(e.get("args", {}).get("hlo_module", ""))
           and "hlo_op" in e.get("args", {})]
    on_device = [e for e in ops if "/device:" in process.get(e["pid"], "")]
    return [(e["args"]["hlo_op"], float(e["dur"])) for e in (on_device or ops)]


def epoch_piece(task_id: int):
    """The donating epoch function of the default config (`config.PRESETS["paper"]`) for task_id, and the fresh carry
    of its seeds (`epoch_profile.fresh_carry`)."""
    cfg = config_lib.PRESETS["paper"]
    robot = model.load(cfg.model)
    task = compose.make_task(cfg, robot, task_id)
    what = (f"default config, {cfg.train.seeds} seeds x {cfg.train.num_envs} envs, K={cfg.train.steps_per_epoch}, "
            f"G={cfg.train.updates_per_epoch}, {cfg.model.integrator}")
    return task.epoch_fn, (epoch_profile.fresh_carry(task),), what


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--task", type=int, default=1, choices=(1, 2))
    p.add_argument("--integrator", default=model.ModelConfig.integrator, choices=sorted(model.INTEGRATORS))
    p.add_argument("--piece", default="control period")
    p.add_argument("--calls", type=int, default=3)
    p.add_argument("--top", type=int, default=30)
    p.add_argument("--updates", type=int, default=50, help="updates per call of a learner piece")
    a = p.parse_args()
    start = time.perf_counter()
    progress = lambda what: print(f"{time.perf_counter() - start:7.1f} s: {what}", flush=True)  # noqa: E731
    if a.piece == "epoch":
        fn, args, what = epoch_piece(a.task)
    elif a.piece in learner_throughput.PIECES:
        fn, args = learner_throughput.build_pieces(a.task, a.batch, a.updates)[a.piece]
        what = f"minibatch {a.batch}, {a.updates} updates"
    else:
        robot = model.load(model.ModelConfig(integrator=a.integrator))
        env = E.make_env(robot, E.EnvConfig(), C.ControllerConfig(), a.task)
        pieces = step_anatomy.build_pieces(robot, env, a.batch)
        if a.piece not in pieces:
            p.error(f"--piece {a.piece!r}: one of {', '.join([*pieces, *learner_throughput.PIECES, 'epoch'])}")
        fn, args = pieces[a.piece]
        what = f"batch {a.batch}, {a.integrator}, {env.substeps} substeps"
    progress(f"built {a.piece!r}")
    compiled = fn.lower(*args).compile()
    progress("compiled")
    hlo = compiled.as_text()
    module = re.search(r"HloModule\s+([\w.\-]+)", hlo).group(1)
    origins = op_origins(hlo)

    def call(args):
        """One call; the next call's arguments (an epoch donates its carry: the next starts from the one returned)."""
        out = jax.block_until_ready(compiled(*args))
        return (out[0],) if a.piece == "epoch" else args

    with device_turn():
        args = call(args)
        with tempfile.TemporaryDirectory() as trace_dir:
            with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
                t0 = time.perf_counter()
                for _ in range(a.calls):
                    args = call(args)
                wall_us = 1e6 * (time.perf_counter() - t0) / a.calls
            progress(f"ran {a.calls} calls under the profiler, its trace written")
            events = op_events(trace_dir, module)
            progress(f"read {len(events):,} op events from the trace")
    if not events:
        raise SystemExit(f"no op events of module {module} in the profile")
    by_line, by_kind = collections.defaultdict(lambda: [0.0, 0]), collections.defaultdict(float)
    by_file = collections.defaultdict(float)
    for op, dur in events:
        ours, kind = origins.get(op, ("?", "?"))
        by_line[(ours, kind)][0] += dur / a.calls
        by_line[(ours, kind)][1] += 1
        by_kind[kind] += dur / a.calls
        by_file[ours.split(":")[0]] += dur / a.calls
    total = sum(by_kind.values())
    unmatched = sorted({op for op, _ in events if op not in origins})
    if unmatched:
        print(f"{len(unmatched)} op names not in the module's HLO, e.g. {', '.join(unmatched[:8])}")
    print(f"{a.piece} ({device_name()}, task {a.task}, {what}): "
          f"{len(events) / a.calls:,.0f} ops per call, {total / 1e3:.2f} ms of op time in {wall_us / 1e3:.2f} ms wall")
    print(f"{'ms per call':>12} {'share':>6} {'ops':>6}  line, op kind")
    top = sorted(by_line.items(), key=lambda item: -item[1][0])[:a.top]
    for (ours, kind), (us, count) in top:
        print(f"{us / 1e3:>12.3f} {us / total:>6.1%} {count / a.calls:>6.0f}  {ours}, {kind}")
    print(f"{'ms per call':>12} {'share':>6}  source file")
    for file, us in sorted(by_file.items(), key=lambda item: -item[1]):
        print(f"{us / 1e3:>12.3f} {us / total:>6.1%}  {file}")
    print(f"{'ms per call':>12} {'share':>6}  op kind")
    for kind, us in sorted(by_kind.items(), key=lambda item: -item[1]):
        print(f"{us / 1e3:>12.3f} {us / total:>6.1%}  {kind}")
    print(json.dumps({"device": device_name(), "task": a.task, "piece": a.piece, "what": what,
                      "ops_per_call": len(events) / a.calls, "op_ms": total / 1e3, "wall_ms": wall_us / 1e3,
                      "by_kind_ms": {k: v / 1e3 for k, v in by_kind.items()},
                      "by_file_ms": {k: v / 1e3 for k, v in by_file.items()},
                      "top": [{"line": line, "kind": k, "ms": us / 1e3, "ops": n / a.calls}
                              for (line, k), (us, n) in top]}))


if __name__ == "__main__":
    main()
