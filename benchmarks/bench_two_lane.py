"""The two-lane synthetic roundabout: generation time, map matching and lane changes against the generator's truth.

    PYTHONPATH=. python benchmarks/bench_two_lane.py [--plot examples/figures/synthetic_two_lane.png]

Prints the done-when figures of issue 13 on the embedded two-lane roundabout (the default root's
``SMIRL_Synthetic_Roundabout_TwoLane``): the CPU and wall seconds of generating it (traffic, map and track
file), the roundabout as the road map describes it (ring lanes, entry and exit lane counts), the share of
tracks that follow the routing graph, the precision and recall of the matched lane changes against the
generator's (same track, same lanelet pair, within ``truth.FRAME_TOLERANCE`` frames), and the NID and ID counts.
``--plot PATH`` draws the map with a few lane-changing tracks coloured by the lane they are matched to;
``--seeds 10,11,...`` also scores 300 s recordings of other seeds, and ``--noise 0.1,0.3`` the first of them with
Gaussian noise of that many metres added to every position before matching.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from roundabout_env.dataset import InteractionDataset
from roundabout_env.scenario import load_scenario
from roundabout_env.synthetic import (DEFAULT_SEED, TWO_LANE_CONFIG, TWO_LANE_DURATION, TWO_LANE_SCENARIO,
                                      RoundaboutGeometry, default_root, make_synthetic_dataset, simulate_traffic)
from roundabout_env.synthetic.map import build_map
from roundabout_env.synthetic.truth import FRAME_TOLERANCE, lane_change_scores, lane_changes

LANE_COLOURS = ("tab:blue", "tab:orange")   # lane 0 (the ring's inner lane, an arm's left lane), lane 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plot", type=Path, default=None, help="PNG of the map with lane-changing tracks")
    ap.add_argument("--tracks", type=int, default=6, help="lane-changing tracks drawn")
    ap.add_argument("--seeds", default="", help="comma-separated seeds of 300 s recordings to score as well")
    ap.add_argument("--noise", default="", help="comma-separated position noise [m] for the first of --seeds")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        c0, w0 = time.process_time(), time.perf_counter()
        make_synthetic_dataset(tmp, seed=DEFAULT_SEED + 2, duration=TWO_LANE_DURATION, config=TWO_LANE_CONFIG,
                               name=TWO_LANE_SCENARIO)
        print(f"generation ({TWO_LANE_DURATION:.0f} s of traffic, map, track file): "
              f"{time.process_time() - c0:.2f} CPU-s, {time.perf_counter() - w0:.2f} s wall")
    sim = simulate_traffic(DEFAULT_SEED + 2, TWO_LANE_DURATION, TWO_LANE_CONFIG)
    _, ids = build_map(RoundaboutGeometry(TWO_LANE_CONFIG))
    sc = load_scenario(InteractionDataset(default_root()), TWO_LANE_SCENARIO, progress=False)
    m = sc.map
    print(f"map: {m.ring_lanes}-lane ring; entries "
          + ", ".join(f"{k} {len(v)}" for k, v in m.arm_lanes(m.entries).items()) + "; exits "
          + ", ".join(f"{k} {len(v)}" for k, v in m.arm_lanes(m.exits).items()) + f"; {len(m.merges)} merges")
    pairs = [(t, mt) for f in sc.files for t, mt in zip(f.tracks, f.matches)]
    follow = sum(mt.follows_graph for _, mt in pairs)
    reasons = Counter(mt.off_graph_reason for _, mt in pairs if not mt.follows_graph)
    print(f"tracks following the routing graph: {follow} / {len(pairs)} ({100 * follow / len(pairs):.1f} %)"
          + (f"; off: {dict(reasons)}" if reasons else ""))
    found = [(t.track_id, int(t.frames[k]), a, b) for t, mt in pairs for k, a, b in mt.lane_changes]
    true = [(c.track_id, c.frame, ids[c.from_lanelet], ids[c.to_lanelet]) for c in lane_changes(sim)]
    s = lane_change_scores(found, true, FRAME_TOLERANCE)
    g = sim.routes.geometry.lanelets
    where = Counter(g[c.from_lanelet].part for c in lane_changes(sim))
    print(f"lane changes: {s['true']} made by the generator ({', '.join(f'{k} {v}' for k, v in sorted(where.items()))}), "
          f"{s['found']} matched; precision {s['precision']:.3f}, recall {s['recall']:.3f} "
          f"(within {FRAME_TOLERANCE} frames; |frame error| median "
          f"{np.median(s['frame_errors']) if s['frame_errors'] else float('nan'):.0f}, "
          f"max {max(s['frame_errors'], default=float('nan'))})")
    from irl.data.demonstrations import load_demonstrations
    for kind in ("NID", "ID"):
        d = load_demonstrations(sc, TWO_LANE_SCENARIO, kind, progress=False)
        extra = (", by merge " + ", ".join(f"{k} {v}" for k, v in sorted(Counter(x.meta["merge"] for x in d.demos).items()))
                 if kind == "ID" else "")
        print(f"{kind}: {len(d)} ({', '.join(f'{k} {v}' for k, v in sorted(Counter(x.split for x in d.demos).items()))}){extra}")
    if args.plot:
        plot(args.plot, m, pairs, {v: k for k, v in ids.items()}, g, args.tracks)
        print(f"wrote {args.plot} ({args.plot.stat().st_size / 1e3:.0f} kB)")
    seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    for k, seed in enumerate(seeds):
        for sigma in [0.0] + ([float(x) for x in args.noise.split(",") if x.strip()] if k == 0 else []):
            s, follow, n = other_recording(seed, sigma, ids, FRAME_TOLERANCE)
            print(f"seed {seed}, 300 s, position noise {sigma:.2f} m: {follow} / {n} tracks follow the graph; "
                  f"lane changes {s['true']} true, {s['found']} matched, precision {s['precision']:.3f}, "
                  f"recall {s['recall']:.3f}, |frame error| max {max(s['frame_errors'], default=0)}")


def other_recording(seed: int, sigma: float, ids: dict, tolerance: int):
    """Lane-change scores of a 300 s two-lane recording of ``seed``, positions perturbed by N(0, sigma^2)."""
    from dataclasses import replace
    from roundabout_env.dataset import read_tracks
    from roundabout_env.matching import MapMatcher
    from roundabout_env.roadmap import RoadMap
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        make_synthetic_dataset(tmp, seed=seed, duration=300.0, config=TWO_LANE_CONFIG, name=TWO_LANE_SCENARIO)
        m = RoadMap.load(Path(tmp) / "maps" / f"{TWO_LANE_SCENARIO}.osm")
        tracks = [replace(t, xy=t.xy + rng.normal(0.0, sigma, t.xy.shape)) if sigma else t
                  for t in read_tracks(Path(tmp) / "recorded_trackfiles" / TWO_LANE_SCENARIO / "vehicle_tracks_000.csv")]
    ms = MapMatcher(m).match(tracks)
    found = [(t.track_id, int(t.frames[k]), a, b) for t, mt in zip(tracks, ms) for k, a, b in mt.lane_changes]
    true = [(c.track_id, c.frame, ids[c.from_lanelet], ids[c.to_lanelet])
            for c in lane_changes(simulate_traffic(seed, 300.0, TWO_LANE_CONFIG))]
    return lane_change_scores(found, true, tolerance), sum(mt.follows_graph for mt in ms), len(ms)


def plot(path: Path, m, pairs, name_of, g, n_tracks: int) -> None:
    from roundabout_env.plotting import draw_map, figure, save_figure, zoom_to
    fig, ax = figure(figsize=(7.5, 7.5))
    draw_map(ax, m)
    changers = [(t, mt) for t, mt in pairs if mt.follows_graph and len({g[name_of[int(x)]].part
                                                                          for _, x, _ in mt.lane_changes}) >= 2]
    changers += [(t, mt) for t, mt in pairs if mt.lane_changes and (t, mt) not in changers]
    for t, mt in changers[:n_tracks]:
        lane = np.array([g[name_of[int(x)]].lane for x in mt.lanelet])
        for k, colour in enumerate(LANE_COLOURS):
            xy = np.where((lane == k)[:, None], t.xy, np.nan)
            ax.plot(*xy.T, color=colour, lw=1.6, zorder=3)
        for k, _, _ in mt.lane_changes:
            ax.plot(*t.xy[k], "kx", ms=6, zorder=4)
    for k, colour in enumerate(LANE_COLOURS):
        ax.plot([], [], color=colour, lw=1.6, label=f"matched to lane {k} ({'inner / left' if k == 0 else 'outer / right'})")
    ax.plot([], [], "kx", label="matched lane change")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{TWO_LANE_SCENARIO}: {min(n_tracks, len(changers))} lane-changing tracks")
    zoom_to(ax, np.concatenate([lane.centerline for lane in m.lanelets.values()]), margin=3.0)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=90, tight=True)


if __name__ == "__main__":
    main()
