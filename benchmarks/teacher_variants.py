"""How far does the detour's family reach? The first task-2 episode of each env (the paper preset's scenes, the keys
of benchmarks/scripted_baseline.py) run under K settings of `planner.detour` at once: the package's own, then K - 1
drawn log-uniformly within the ranges of RANGES (the barrier's rate stays `planner.BARRIER`). Per scene, the
best of the K ("best of K": captured if any setting captured, else timed out if any did not collide, else
collided) is what a teacher that may try every setting from the episode's start, in the simulator, and keep the
best would reach; a few settings chosen greedily on the even scenes and scored on the odd ones say how many it
needs without choosing on the scenes it is scored on.

Prints each setting's outcomes, best of K, the greedy picks; last, one JSON line. --save FILE writes the per-scene
outcomes (npz: success, collided, closest (K, envs); the settings).
Usage: python -m benchmarks.teacher_variants [--envs 256] [--seed 0] [--variants 64] [--variant-seed 0]
       [--episode-steps N] [--save FILE]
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
from benchmarks.scripted_baseline import DETOUR_FLAGS, first_episodes
from mjx_debris import config as config_lib
from mjx_debris import env as E
from mjx_debris import model
from mjx_debris import planner

# the ranges (low, high) each setting is drawn from, log-uniformly; the barrier's rate is not varied
RANGES = {"gain": (1.2, 3.5), "margin": (0.06, 0.22), "link_push": (0.5, 4.0), "turn": (0.3, 3.0),
          "safe": (0.06, 0.14), "spin_weight": (0.02, 0.5)}
NAMES = ("gain",) + tuple(name for name in DETOUR_FLAGS if name != "barrier")
DEFAULTS = {"gain": planner.GAIN, "margin": planner.MARGIN, "link_push": planner.LINK_PUSH, "turn": planner.TURN,
            "safe": planner.SAFE, "spin_weight": planner.SPIN_WEIGHT}


def draw_settings(count: int, seed: int) -> np.ndarray:
    """(count, len(NAMES)) detour settings: the package's defaults first, then log-uniform draws within RANGES."""
    rng = np.random.default_rng(seed)
    low, high = (np.log([RANGES[n][i] for n in NAMES]) for i in (0, 1))
    drawn = np.exp(rng.uniform(low, high, size=(count - 1, len(NAMES))))
    return np.concatenate([np.array([[DEFAULTS[n] for n in NAMES]]), drawn]).astype(np.float32)


def settings_outcomes(env: E.Env, keys, settings: np.ndarray, gamma: float):
    """success, collided, closest, each (K, envs): env i's first episode under the detour with setting k."""
    k, n = len(settings), len(keys)

    def act(state, row):
        return planner.detour(env, row[0], *row[1:3], row[3], planner.BARRIER, *row[4:])(state)

    rows = jnp.repeat(jnp.asarray(settings), n, axis=0)
    success, collided, _, closest, *_ = first_episodes(env, act, jnp.tile(keys, (k, 1)), gamma, rows)
    return tuple(np.asarray(x).reshape(k, n) for x in (success.astype(bool), collided.astype(bool), closest))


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
    p.add_argument("--episode-steps", type=int, help="replaces env.episode_steps (agent steps per episode)")
    p.add_argument("--save", help="npz file for the per-scene outcomes")
    a = p.parse_args()
    if a.variants < 1 or a.envs < 2:
        p.error("--variants needs at least 1, --envs at least 2")
    cfg = config_lib.PRESETS["paper"]
    if a.episode_steps is not None:
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, episode_steps=a.episode_steps))
    if problems := cfg.problems():
        p.error("; ".join(problems))
    env = E.make_env(model.load(cfg.model), cfg.env, cfg.controller, 2)
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.envs)
    settings = draw_settings(a.variants, a.variant_seed)
    t0 = time.perf_counter()
    success, collided, closest = settings_outcomes(env, keys, settings, cfg.td3.gamma)
    seconds = time.perf_counter() - t0
    rows = [{**dict(zip(NAMES, map(float, s))), "success": float(sc.mean()), "collision": float(co.mean())}
            for s, sc, co in zip(settings, success, collided)]
    print(f"{a.variants} detour settings x {a.envs} scenes (keys of seed {a.seed}; {device_name()}), "
          f"{seconds:.1f} s compile included")
    for i in np.argsort([-r["success"] for r in rows]):
        r = rows[i]
        print(f"  setting {i:3d}: " + " ".join(f"{n} {r[n]:.3g}" for n in NAMES)
              + f": success {r['success']:.3f}, debris collision {r['collision']:.3f}")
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
    if a.save:
        np.savez(a.save, success=success, collided=collided, closest=closest, settings=settings,
                 names=np.array(NAMES))
    print(json.dumps({"device": device_name(), "envs": a.envs, "seed": a.seed, "variants": a.variants,
                      "variant_seed": a.variant_seed, "episode_steps": cfg.env.episode_steps, "seconds": seconds,
                      "settings": rows, "best_of": union, "greedy_on_even_scored_on_odd": greedy}))


if __name__ == "__main__":
    main()
