"""How long ``gymnasium.make("SMIRLRoundabout-v0")`` takes, each in a fresh interpreter after a first make of
the synthetic roundabout (which imports what a make loads lazily: scipy.signal, numba, lanelet2), and warm
also as the process's first make (those imports inside it): without the episode cache (``cache_episodes=False``: the
scenario's tracks and cached matches read, the episodes extracted, what every make paid before), cold (no
episode entry yet: extracted and stored) and warm (the entry read); and SB3's ``make_vec_env`` with 2 workers
(Dummy, and Subproc with fork and with forkserver, SB3's default, whose workers are fresh interpreters that
import everything again) from the warm cache.

    PYTHONPATH=$PWD python benchmarks/bench_env_startup.py [--data-root ../shared/interaction] [--json-dir results]

Uses ``$SMIRL_CACHE``: the map matches there are kept (run once before to have them warm, as the "before"
row assumes); the episode entries of the measured selections are removed before each cold run. Times
depend on the machine's load: compare rows of one run only.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = (("DR_USA_Roundabout_FT", "ID", "train"), ("DR_USA_Roundabout_SR", "NID", "train"),
         ("DR_USA_Roundabout_EP", "ID", "train"), ("DR_USA_Roundabout_FT", "drive", "test"), (None, "NID", "train"))
PROBE = """
import json, sys, time
t = time.perf_counter()
import gymnasium
import irl.rl.environment
from roundabout_env.registration import ENV_ID, register_envs
register_envs()
imported = time.perf_counter() - t
config, vec, prewarm = json.loads(sys.argv[1]), sys.argv[2], sys.argv[3] == "1"
if prewarm:   # what a make imports on first use (scipy.signal, numba, lanelet2) and numba's cached code, first;
    # on the synthetic test split, so that the synthetic row's (train) entry is not written by it
    gymnasium.make(ENV_ID, config={"split": "test"}).close()
    imported = time.perf_counter() - t
if vec != "none":   # imported before the clock starts: stable-baselines3 imports torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
t, cpu = time.perf_counter(), time.process_time()
if vec == "none":
    env = gymnasium.make(ENV_ID, config=config)
    n = len(env.unwrapped.demonstrations)
else:
    cls, kw = (DummyVecEnv, {}) if vec == "dummy" else (SubprocVecEnv, {"start_method": vec.split("-")[1]})
    # "module:id": workers started by forkserver import the package, which registers the id
    env = make_vec_env("roundabout_env:" + ENV_ID, n_envs=2, seed=0, env_kwargs={"config": config}, vec_env_cls=cls,
                       vec_env_kwargs=kw)
    env.reset()
    n = env.num_envs
made, cpu = time.perf_counter() - t, time.process_time() - cpu
env.close()
print(json.dumps({"import": imported, "make": made, "cpu": cpu, "n": n}))
"""


def probe(config: dict, vec: str = "none", prewarm: bool = True) -> dict:
    """Times of one make in a fresh interpreter: ``prewarm``: after a first make of the synthetic roundabout
    (the lazily imported modules loaded), else as the first make of the process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "offscreen"}
    out = subprocess.run([sys.executable, "-c", PROBE, json.dumps(config), vec, "1" if prewarm else "0"],
                         capture_output=True, text=True, env=env, cwd=ROOT)
    if out.returncode:
        raise SystemExit(f"probe failed for {config} ({vec}): {out.stderr.strip().splitlines()[-1]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def drop_entries(scenario: str, episodes: str, split: str) -> None:
    """Remove the episode cache entries of a selection (the next make is cold)."""
    from roundabout_env.cache import cache_root
    for p in (cache_root() / "episodes").glob(f"{scenario}_{episodes}_*_{split}_*.npz"):
        p.unlink()


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data-root", default=str(ROOT.parent / "shared" / "interaction"))
    p.add_argument("--json-dir", default=None, help="write the result file env_startup.json here")
    args = p.parse_args(argv)
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO
    print(f"load average {os.getloadavg()[0]:.1f} (2 cores shared: times are under this load)")
    rows, vec_rows = [], []
    for scenario, episodes, split in CASES:
        config = {"episodes": episodes, "split": split}
        if scenario is not None:
            config.update(data_root=args.data_root, scenario=scenario)
        name = f"{scenario or SYNTHETIC_SCENARIO} {episodes} {split}"
        before = probe({**config, "cache_episodes": False})
        drop_entries(scenario or SYNTHETIC_SCENARIO, episodes, split)
        cold, warm, first = probe(config), probe(config), probe(config, prewarm=False)
        rows.append([name, before["n"], round(before["make"], 2), round(cold["make"], 2), round(warm["make"], 2),
                     round(warm["cpu"], 2), round(first["make"], 2), round(first["import"], 2)])
        print(f"{name:36s} {before['n']:4d} episodes  make: no episode cache {before['make']:6.2f} s, "
              f"cold {cold['make']:6.2f} s, warm {warm['make']:5.2f} s ({warm['cpu']:.2f} CPU-s); warm as a "
              f"process's first make {first['make']:.2f} s after {first['import']:.2f} s of imports", flush=True)
        if episodes == "ID" and scenario == "DR_USA_Roundabout_FT":
            for vec in ("dummy", "subproc-fork", "subproc-forkserver"):
                r = probe(config, vec)
                vec_rows.append([name, vec, round(r["make"], 2)])
                print(f"{'':36s} make_vec_env, 2 workers ({vec}), warm: {r['make']:.2f} s (with the first reset)",
                      flush=True)
    if args.json_dir:
        from irl.results import write_result
        path = write_result("env_startup", {
            "make": {"columns": ["episodes", "count", "no episode cache [s]", "cold [s]", "warm [s]", "warm [CPU-s]",
                                 "warm, first make of a process [s]", "imports before it [s]"],
                     "rows": rows, "note": f"gymnasium.make in a fresh interpreter after a first make of the synthetic "
                                           f"roundabout (lazy imports done), and as the process's first make; "
                                           f"load average {os.getloadavg()[0]:.1f} on 2 shared cores"},
            "vec": {"columns": ["episodes", "vec env", "make_vec_env + reset, 2 workers, warm [s]"],
                    "rows": vec_rows}},
            code=["irl/data", "irl/rl/environment.py", "roundabout_env/env", "roundabout_env/cache.py",
                  "benchmarks/bench_env_startup.py"], data=args.data_root, out_dir=args.json_dir)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
