"""How far does the detour's family reach? The first task-2 episode of each env (the paper preset's scenes, the keys
of research/scripted_baseline.py) run under K settings of `planner.detour` at once: the package's own, then K - 1
drawn log-uniformly within the ranges of RANGES (the barrier's rate stays the package's). Per scene, the
best of the K ("best of K": captured if any setting captured, else timed out if any did not collide, else
collided) is what a teacher that may try every setting from the episode's start, in the simulator, and keep the
best would reach; a few settings chosen greedily on the even scenes and scored on the odd ones say how many it
needs without choosing on the scenes it is scored on.
With --select-every R (and --horizon H, --select K), the same scenes also run under a selecting teacher, a policy:
every R agent steps it simulates each of the first K settings for H steps from the state reached (the env is
deterministic in task 2, so the rollout is what that setting would do), and acts for the next R steps with the one
whose rollout ends best (a capture, the earliest first; then the least distance to the capture point at its end;
a collision last).

Prints each setting's outcomes, best of K, the greedy picks; last, one JSON line. --save FILE writes the per-scene
outcomes (npz: success, collided, closest (K, envs); the settings).
Usage: python -m research.teacher_variants [--envs 256] [--seed 0] [--variants 64] [--variant-seed 0]
       [--range NAME LOW HIGH ...] [--episode-steps N] [--save FILE] [--chunk C] [--select-every R] [--horizon H]
       [--select K] [--select-only]
"""

import argparse
import dataclasses
import json
import time

import mjx_debris  # noqa: F401  (XLA CPU flag before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import device_name
from research.scripted_baseline import DETOUR_FLAGS, episode_start, first_episode_steps, first_episodes
from mjx_debris import config as config_lib
from mjx_debris import compose
from mjx_debris import env as E
from mjx_debris import model
from mjx_debris import planner

# the ranges (low, high) each setting is drawn from, log-uniformly; the barrier's rate is not varied
RANGES = {"gain": (1.2, 3.5), "margin": (0.06, 0.22), "link_push": (0.5, 4.0), "turn": (0.3, 3.0),
          "safe": (0.06, 0.14), "spin_weight": (0.02, 0.5)}
NAMES = ("gain",) + tuple(name for name in DETOUR_FLAGS if name != "barrier")


def draw_settings(count: int, seed: int, ranges: dict = RANGES) -> np.ndarray:
    """(count, len(NAMES)) detour settings: the package's defaults first, then log-uniform draws within `ranges`."""
    rng = np.random.default_rng(seed)
    low, high = (np.log([ranges[n][i] for n in NAMES]) for i in (0, 1))
    drawn = np.exp(rng.uniform(low, high, size=(count - 1, len(NAMES))))
    return np.concatenate([np.array([[planner.DETOUR[n] for n in NAMES]]), drawn]).astype(np.float32)


def act(env: E.Env, state: E.State, row: jnp.ndarray) -> jnp.ndarray:
    """The detour's action with the setting `row` (NAMES' order)."""
    return planner.detour(env, **dict(zip(NAMES, row)))(state)


def settings_outcomes(env: E.Env, keys, settings: np.ndarray, gamma: float, chunk: int):
    """success, collided, closest, each (K, envs): env i's first episode under the detour with setting k, `chunk`
    settings per call of one compiled program (the last chunk padded with its last setting)."""
    n = len(keys)
    run = jax.jit(lambda rows: first_episodes(env, lambda state, row: act(env, state, row),
                                              jnp.tile(keys, (chunk, 1)), gamma, jnp.repeat(rows, n, axis=0))[:4])
    parts = []
    for start in range(0, len(settings), chunk):
        rows = settings[start:start + chunk]
        rows = np.concatenate([rows, np.repeat(rows[-1:], chunk - len(rows), axis=0)])
        parts.append([np.asarray(x).reshape(chunk, n) for x in run(jnp.asarray(rows))])
    success, collided, _, closest = (np.concatenate(x)[:len(settings)] for x in zip(*parts))
    return success.astype(bool), collided.astype(bool), closest


def rollout_cost(env: E.Env, state: E.State, row: jnp.ndarray, horizon: int) -> jnp.ndarray:
    """The cost of `horizon` agent steps from `state` under setting `row`: -1 + 0.001 t for a capture at step t,
    10 - 0.001 t for a collision, else the ee's distance (m) from the capture point at the end (or where the
    episode ran out of time)."""

    def step(carry, _):
        s, ended, captured, collided, distance, t = carry
        s = env.step(s, act(env, s, row))
        done = s.terminated | s.truncated
        first = ~ended & done
        captured = captured | (first & s.final["success"])
        collided = collided | (first & s.terminated & ~s.final["success"])
        distance = jnp.where(ended, distance, s.metrics["distance"])
        return (s, ended | done, captured, collided, distance, t + (~ended).astype(jnp.int32)), None

    false = jnp.array(False)
    (_, _, captured, collided, distance, t), _ = jax.lax.scan(
        step, (state, false, false, false, jnp.array(0.0), jnp.array(0)), None, length=horizon)
    return jnp.where(captured, -1.0 + 0.001 * t, jnp.where(collided, 10.0 - 0.001 * t, distance))


def selected_outcomes(env: E.Env, keys, settings: np.ndarray, every: int, horizon: int, gamma: float):
    """success, collided, closest (envs,) of each env's first episode under the selecting teacher of the module
    docstring, and the setting it chose at each of its choices (envs, choices)."""
    rows = jnp.asarray(settings)
    choices = -(-env.cfg.episode_steps // every)

    def one(key):
        def block(carry, _):
            costs = jax.vmap(lambda row: rollout_cost(env, carry[0], row, horizon))(rows)
            k = jnp.argmin(costs)
            carry, (success, collided, *_) = first_episode_steps(env, lambda s: act(env, s, rows[k]), carry, every,
                                                                 gamma)
            return carry, (success, collided, k)

        carry, (success, collided, chosen) = jax.lax.scan(block, episode_start(env, key), None, length=choices)
        return jnp.sum(success) > 0, jnp.sum(collided) > 0, carry[2], chosen

    success, collided, closest, chosen = jax.jit(jax.vmap(one))(keys)
    return np.asarray(success), np.asarray(collided), np.asarray(closest), np.asarray(chosen)


def best_of(success: np.ndarray, collided: np.ndarray) -> dict:
    """Per-scene best of the settings (rows): rates of captured (any row), timed out (no capture, some row did not
    collide) and collided (every row)."""
    captured = success.any(axis=0)
    all_collided = collided.all(axis=0)
    return {"success": float(captured.mean()), "collision": float(all_collided.mean()),
            "timeout": float((~captured & ~all_collided).mean())}


def greedy_picks(success: np.ndarray, count: int) -> list[int]:
    """`count` rows chosen one at a time, each capturing the most scenes that the rows before it did not."""
    picks, covered = [], np.zeros(success.shape[1], bool)
    for _ in range(min(count, len(success))):
        gains = (success & ~covered).sum(axis=1)
        gains[picks] = -1
        picks.append(int(np.argmax(gains)))
        covered |= success[picks[-1]]
    return picks


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--seed", type=int, default=0, help="the env keys (scripted_baseline's --seed)")
    p.add_argument("--variants", type=int, default=64, help="K, the package's setting included")
    p.add_argument("--variant-seed", type=int, default=0)
    p.add_argument("--range", nargs=3, action="append", default=[], metavar=("NAME", "LOW", "HIGH"),
                   help=f"replaces RANGES[NAME] for the draws (repeatable; NAME one of {', '.join(NAMES)})")
    p.add_argument("--episode-steps", type=int, help="replaces env.episode_steps (agent steps per episode)")
    p.add_argument("--save", help="npz file for the per-scene outcomes")
    p.add_argument("--chunk", type=int, help="settings per compiled call (default: all at once)")
    p.add_argument("--select-every", type=int, help="R: also run the selecting teacher, choosing every R steps")
    p.add_argument("--horizon", type=int, default=40, help="H: the selecting teacher's rollouts (agent steps)")
    p.add_argument("--select", type=int, default=16, help="K: the selecting teacher tries the first K settings")
    p.add_argument("--select-only", action="store_true",
                   help="run the selecting teacher alone, not each setting's own episodes (best of K)")
    a = p.parse_args()
    if a.variants < 1 or a.envs < 2 or (a.chunk is not None and a.chunk < 1):
        p.error("--variants and --chunk need at least 1, --envs at least 2")
    ranges = dict(RANGES)
    for name, low, high in a.range:
        if name not in RANGES:
            p.error(f"--range {name}: not a detour setting ({', '.join(NAMES)})")
        try:
            ranges[name] = (float(low), float(high))
        except ValueError:
            p.error(f"--range {name} {low} {high}: LOW and HIGH must be numbers")
        if not 0 < ranges[name][0] <= ranges[name][1]:
            p.error(f"--range {name} {low} {high}: needs 0 < LOW <= HIGH (the draws are log-uniform)")
    if a.select_only and a.select_every is None:
        p.error("--select-only needs --select-every")
    if a.select_every is not None and (a.select_every < 1 or a.horizon < 1 or not 1 <= a.select <= a.variants):
        p.error("--select-every and --horizon need at least 1, --select between 1 and --variants")
    cfg = config_lib.PRESETS["paper"]
    if a.episode_steps is not None:
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, episode_steps=a.episode_steps))
    if problems := cfg.problems():
        p.error("; ".join(problems))
    env = compose.make_env(model.load(cfg.model), cfg, 2)
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.envs)
    settings = draw_settings(a.variants, a.variant_seed, ranges)
    union = greedy = seconds = None
    rows, arrays = [], {"settings": settings, "names": np.array(NAMES)}
    if not a.select_only:
        t0 = time.perf_counter()
        success, collided, closest = settings_outcomes(env, keys, settings, cfg.td3.gamma, a.chunk or a.variants)
        seconds = time.perf_counter() - t0
        rows = [{**dict(zip(NAMES, map(float, s))), "success": float(sc.mean()), "collision": float(co.mean())}
                for s, sc, co in zip(settings, success, collided)]
        print(f"{a.variants} detour settings x {a.envs} scenes (keys of seed {a.seed}; {device_name()}), "
              f"{seconds:.1f} s compile included")
        for i in np.argsort([-r["success"] for r in rows]):
            r = rows[i]
            print(f"  setting {i:3d}: " + " ".join(f"{n} {r[n]:.3g}" for n in NAMES)
                  + f": success {r['success']:.3f}, debris collision {r['collision']:.3f}")
        arrays |= {"success": success, "collided": collided, "closest": closest}
        union = best_of(success, collided)
        print(f"best of {a.variants}: success {union['success']:.3f}, debris collision {union['collision']:.3f}, "
              f"timeout {union['timeout']:.3f}")
        even, odd = slice(0, None, 2), slice(1, None, 2)
        picks = greedy_picks(success[:, even], 8)
        greedy = []
        for count in (1, 2, 4, 8):
            chosen = picks[:count]
            scored = best_of(success[chosen][:, odd], collided[chosen][:, odd])
            greedy.append({"settings": chosen, **scored})
            print(f"  {count} picked on the even scenes {chosen}, on the odd ones: success {scored['success']:.3f}, "
                  f"debris collision {scored['collision']:.3f}")
    selected = None
    if a.select_every is not None:
        t0 = time.perf_counter()
        sel_success, sel_collided, sel_closest, chosen = selected_outcomes(
            env, keys, settings[:a.select], a.select_every, a.horizon, cfg.td3.gamma)
        selected = {"every": a.select_every, "horizon": a.horizon, "settings": a.select,
                    "seconds": time.perf_counter() - t0, "success": float(sel_success.mean()),
                    "collision": float(sel_collided.mean()), "median_closest_m": float(np.median(sel_closest)),
                    "best_of_the_same": None if a.select_only else best_of(success[:a.select], collided[:a.select]),
                    "choices_of_setting_0": float(np.mean(chosen == 0))}
        arrays |= {"selected_success": sel_success, "selected_collided": sel_collided, "selected_choices": chosen}
        same = selected["best_of_the_same"]
        print(f"selecting teacher (the first {a.select} settings, every {a.select_every} steps, rollouts of "
              f"{a.horizon}; {selected['seconds']:.1f} s compile included): success {selected['success']:.3f}, "
              f"debris collision {selected['collision']:.3f}, median closest approach "
              f"{selected['median_closest_m']:.3f} m; "
              + ("" if same is None else f"best of the same {a.select} from the start: success {same['success']:.3f}; ")
              + f"setting 0 in {selected['choices_of_setting_0']:.2f} of the choices")
    if a.save:
        np.savez(a.save, **arrays)
    print(json.dumps({"device": device_name(), "envs": a.envs, "seed": a.seed, "variants": a.variants,
                      "variant_seed": a.variant_seed, "ranges": ranges, "episode_steps": cfg.env.episode_steps,
                      "seconds": seconds, "settings": rows, "best_of": union, "greedy_on_even_scored_on_odd": greedy,
                      "selected": selected}))


if __name__ == "__main__":
    main()
