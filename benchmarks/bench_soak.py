"""Soak test of SMIRLRoundabout-v0: many random steps per action mode, on the synthetic roundabout and on FT.

    PYTHONPATH=. python benchmarks/bench_soak.py [--data-root ../shared/interaction] [--steps 10000]

Prints steps/s and the resident memory (RSS) after a warm-up and at the end, per (data, action mode).
Every observation must lie in the observation space and every observation and reward must be finite;
an exception or a NaN ends the run with a non-zero status. Episodes reset when they end, so the run
walks through many demonstrations (each episode's agents, proposals and features are rebuilt).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium
import numpy as np
from tqdm.auto import tqdm

from roundabout_env.registration import ENV_ID, register_envs

WARMUP = 200   # steps before the first RSS reading (imports, caches and the first episodes are loaded)


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def finite(x) -> bool:
    parts = x.values() if isinstance(x, dict) else [x]
    return all(np.isfinite(np.asarray(p, float)).all() for p in parts)


def soak(config: dict, steps: int, seed: int = 0, label: str = "") -> dict:
    env = gymnasium.make(ENV_ID, config=config)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    episodes, before, t0 = 1, None, None
    for k in tqdm(range(steps), desc=label, unit="step", leave=False):
        if k == WARMUP:
            before, t0 = rss_mb(), time.perf_counter()
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        if not (finite(obs) and np.isfinite(reward) and env.observation_space.contains(obs)):
            raise AssertionError(f"{label}: step {k}: a non-finite or out-of-space observation or reward")
        if terminated or truncated:
            obs, _ = env.reset()
            episodes += 1
    wall = time.perf_counter() - t0
    env.close()
    return {"steps": steps, "episodes": episodes, "steps_per_s": (steps - WARMUP) / wall,
            "rss_before_mb": before, "rss_after_mb": rss_mb()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data-root", default="../shared/interaction", help="INTERACTION root (FT); skipped if absent")
    p.add_argument("--steps", type=int, default=10_000)
    args = p.parse_args(argv)
    register_envs()
    data = {"synthetic": {}}
    if (Path(args.data_root) / "maps" / "DR_USA_Roundabout_FT.osm").is_file():
        data["FT"] = {"data_root": str(args.data_root), "scenario": "DR_USA_Roundabout_FT"}
    else:
        print(f"no FT data under {args.data_root}: the synthetic roundabout only")
    modes = {"continuous": {"type": "continuous"}, "proposal": {"type": "proposal"}}
    rows = []
    for name, base in data.items():
        for mode, action in modes.items():
            r = soak({**base, "action": action}, args.steps, label=f"{name} {mode}")
            rows.append((name, mode, r))
            print(f"{name:9s} {mode:10s} {r['steps']} steps, {r['episodes']} episodes: {r['steps_per_s']:7.1f} steps/s, "
                  f"RSS {r['rss_before_mb']:.0f} MB after {WARMUP} steps -> {r['rss_after_mb']:.0f} MB at the end "
                  f"({r['rss_after_mb'] - r['rss_before_mb']:+.0f} MB); no exception, no NaN", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
