"""Steps per second of SMIRLRoundabout-v0 (no rendering, FT with all its recorded agents replayed) and of
highway-env's roundabout-v0, both at 10 Hz simulation and policy frequency, and their ratio, in one run.

    PYTHONPATH=. python benchmarks/bench_env.py [--data-root ../shared/interaction] [--steps 2000] [--files 5]
        [--json-dir results]

SMIRLRoundabout-v0 is measured twice: on the FT ID demonstrations (every agent recorded near the pair,
about 9 on the road), and on episodes built here from the first ``--files`` FT track files overlaid on
one clock (ego = one track, agents = every other track recorded meanwhile; 5 files give about 33 agents
on the road), the density of the 30-agent target; and on the busiest single FT recording (the most vehicles
recorded at once) with its agents replayed and with every agent reactive (``idm``: gap acceptance, leader
search, spawn checks). The ego follows its log (``log_action``).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium
import highway_env  # noqa: F401
import numpy as np

from roundabout_env.registration import ENV_ID, register_envs

SCENARIO = "DR_USA_Roundabout_FT"


def busiest_file(root: Path) -> tuple[int, float]:
    """(index, mean vehicles on the road) of the FT track file with the most vehicles recorded at once."""
    from roundabout_env.dataset import InteractionDataset, read_tracks
    best = (-1, -1.0)
    for tf in InteractionDataset(root).track_files(SCENARIO):
        tracks = read_tracks(tf.path)
        span = max(t.last_frame for t in tracks) - min(t.first_frame for t in tracks) + 1
        best = max(best, (tf.index, sum(len(t) for t in tracks) / span), key=lambda b: b[1])
    return best


def raw_episodes(root: Path, files: int = 1, min_frames: int = 100, max_episodes: int = 20,
                 indices: list[int] | None = None):
    """Demonstration-like episodes straight from FT track files: every agent recorded meanwhile is replayed.
    ``files`` > 1 overlays the first files on one clock (frames counted from each file's start) to reach
    the density of the 30-agent target (overlapping agents are replayed all the same)."""
    import dataclasses
    from irl.data.demonstrations import Demonstration
    from roundabout_env.episode import Agents
    from roundabout_env.dataset import InteractionDataset, read_tracks
    from roundabout_env.reference import ReferencePath, resample_polyline

    ds = InteractionDataset(root)
    road_map = ds.load_map(SCENARIO)
    tracks = []
    chosen = [ds.track_file(SCENARIO, i) for i in indices] if indices is not None else ds.track_files(SCENARIO)[:files]
    for tf in chosen:
        part = read_tracks(tf.path)
        f0 = min(t.first_frame for t in part)
        tracks += [dataclasses.replace(t, track_id=t.track_id + 10000 * tf.index, frames=t.frames - f0)
                   for t in part]
    demos = []
    for ego in tracks:
        if len(ego) < min_frames or np.hypot(*(ego.xy[-1] - ego.xy[0])) < 30:
            continue
        frames = ego.frames
        others = [t for t in tracks if t is not ego and t.first_frame <= frames[-1] and t.last_frame >= frames[0]]
        xy = np.full((len(others), len(frames), 2), np.nan)
        hd = np.full((len(others), len(frames)), np.nan)
        sp = np.full((len(others), len(frames)), np.nan)
        valid = np.zeros((len(others), len(frames)), bool)
        for i, t in enumerate(others):
            p, ok = t.at_frames(frames)
            idx = frames[ok] - t.first_frame
            xy[i], valid[i] = p, ok
            hd[i, ok], sp[i, ok] = t.kin.heading[idx], t.kin.speed[idx]
        ref_xy = resample_polyline(ego.kin.xy, 1.0)
        ref = ReferencePath(ref_xy, np.full(len(ref_xy), 2.0), np.full(len(ref_xy), 2.0))
        agents = Agents(np.array([t.track_id for t in others]), xy, hd, sp, np.array([t.length for t in others]),
                        np.array([t.width for t in others]), valid)
        demos.append(Demonstration(key=f"{SCENARIO}/000/{ego.track_id}", kind="NID", scenario=SCENARIO,
                                   file_index=0, track_id=ego.track_id, frames=frames, xy=ego.xy, length=ego.length,
                                   width=ego.width, route=("?", "?"), lanelets=(), reference=ref,
                                   v_des=road_map.speed_limit, agents=agents, split="train"))
        if len(demos) >= max_episodes:
            break
    return road_map, demos


def make_smirl(root: Path, files: int, mode: str = "log", busiest: int | None = None):
    register_envs()
    if busiest is not None:
        road_map, demos = raw_episodes(root, indices=[busiest])
        return gymnasium.make(ENV_ID, demonstrations=demos, road_map=road_map,
                              config={"terminate_on_collision": False, "agents": {"mode": mode}}), \
            f"FT file {busiest:03d} (the busiest), every agent {mode}"
    if files > 0:
        road_map, demos = raw_episodes(root, files)
        # overlaid files put agents on top of each other: keep driving through contacts instead of resetting
        return gymnasium.make(ENV_ID, demonstrations=demos, road_map=road_map,
                              config={"terminate_on_collision": False}), f"raw FT tracks, {files} files overlaid"
    env = gymnasium.make(ENV_ID, config={"data_root": str(root), "scenario": SCENARIO, "episodes": "ID",
                                         "split": "all"})
    return env, "FT ID demonstrations"


def rate(env, steps: int, action_fn) -> tuple[float, float]:
    """(steps/s, mean number of other vehicles on the road)."""
    env.reset(seed=0)
    for _ in range(20):   # warm-up: imports, caches
        env.step(action_fn(env))
    env.reset(seed=0)
    counts = []
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(action_fn(env))
        counts.append(len(env.unwrapped.road.vehicles) - 1)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0), float(np.mean(counts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-root", default=str(Path(__file__).resolve().parents[1] / ".." / "shared" / "interaction"))
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--files", type=int, default=5, help="overlay this many FT track files (density)")
    ap.add_argument("--json-dir", default=None, help="write env_throughput.json here")
    args = ap.parse_args()
    root = Path(args.data_root)
    if not (root / "maps").is_dir():
        raise SystemExit(f"no INTERACTION data at {root} (pass --data-root)")
    hw = gymnasium.make("roundabout-v0", config={"simulation_frequency": 10, "policy_frequency": 10})
    r_hw, n_hw = rate(hw, args.steps, lambda e: 1)
    rows = []
    busiest, density = busiest_file(root)
    print(f"busiest FT recording: vehicle_tracks_{busiest:03d}.csv, {density:.1f} vehicles recorded at once on average")
    for files, mode, b in ((0, "log", None), (args.files, "log", None), (0, "log", busiest), (0, "idm", busiest)):
        env, source = make_smirl(root, files, mode, b)
        rows.append((source, *rate(env, args.steps, lambda e: e.unwrapped.log_action())))
        env.close()
    r_hw2, _ = rate(hw, args.steps, lambda e: 1)   # again after: the machine's load drifts
    r_hw = (r_hw + r_hw2) / 2
    print(f"roundabout-v0 (10/10 Hz, {n_hw:.1f} vehicles): {r_hw:8.1f} steps/s (mean of a run before and after)")
    for source, r, n in rows:
        print(f"SMIRLRoundabout-v0 ({source}, {n:.1f} agents on the road on average): {r:8.1f} steps/s, "
              f"ratio {r / r_hw:.2f}x")
    if args.json_dir:
        from irl.results import write_result
        table = {"columns": ["environment", "agents on the road (mean)", "steps/s", "ratio to roundabout-v0"],
                 "rows": [["highway-env roundabout-v0", round(n_hw, 1), round(r_hw, 1), 1.0]]
                 + [[f"SMIRLRoundabout-v0, {src}", round(n, 1), round(r, 1), round(r / r_hw, 2)] for src, r, n in rows]}
        path = write_result("env_throughput", {"steps": table}, code=["roundabout_env/env", "benchmarks/bench_env.py"],
                            data=[SCENARIO], seeds=[0], out_dir=args.json_dir)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
