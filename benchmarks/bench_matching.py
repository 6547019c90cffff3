"""Map matching on every roundabout of a dataset root: load time uncached, off-graph tracks by reason, lane changes.

    PYTHONPATH=. python benchmarks/bench_matching.py [--data-root ../shared/interaction] [--workers 2]

Per scenario: wall and CPU seconds of reading and map-matching every track file without the match
cache (the done-when figure of FT is < 15 s), the share of tracks that leave the routing graph, by reason
(``off_map``: a position far from every lanelet inside the mapped area; ``wrong_way``: on lanes it cannot
be matched to, against them; ``no_connection``: a step the map does not contain, listed by lanelet pair),
the share of those among tracks that use the ring, the tracks that follow the map only through steps its
geometry holds (to the oncoming lane beside, onto an overlapping lanelet), by reason and step, and the
number of tracks that change lanes. ``--plot DIR`` also draws, per scenario, the tracks that leave the graph
(red) and those that change lanes (blue, a dot where the change is) on the map: ``DIR/matching_<scenario>.png``.
"""
from __future__ import annotations

import argparse
import os
import resource
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from roundabout_env.dataset import InteractionDataset
from roundabout_env.scenario import load_scenario


def cpu_seconds() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default="../shared/interaction")
    ap.add_argument("--scenarios", nargs="*", help="default: every scenario of the root")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--plot", type=Path, default=None, help="folder for one PNG per scenario")
    args = ap.parse_args()
    ds = InteractionDataset(args.data_root)
    print(f"load average {os.getloadavg()[0]:.1f}")
    for name in args.scenarios or [n for n in ds.scenarios if not n.startswith(".")]:
        t0, c0 = time.perf_counter(), cpu_seconds()
        sc = load_scenario(ds, name, progress=False, workers=args.workers, cache=False)
        wall, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        matches = [mt for f in sc.files for mt in f.matches]
        off = [mt for mt in matches if not mt.follows_graph]
        ring = [mt for mt in matches if set(mt.sequence) & sc.map.ring_lanelets]
        off_ring = [mt for mt in ring if not mt.follows_graph]
        reasons = Counter(mt.off_graph_reason for mt in off)
        steps = Counter(f"{a}->{b}" for mt in off for a, b in mt.jumps)
        changing = [mt for mt in matches if mt.follows_graph and mt.lane_changes]
        geometric = [mt for mt in matches if mt.follows_graph and mt.geometric]
        geo_steps = Counter(f"{a}->{b} {r}" for mt in geometric for a, b, r in mt.geometric)
        print(f"{name}: {len(sc.files)} files, {len(matches)} tracks; load+match uncached {wall:.1f} s wall, "
              f"{cpu:.1f} CPU-s")
        print(f"  off graph {len(off)} ({100 * len(off) / len(matches):.1f} %): "
              + ", ".join(f"{k} {v}" for k, v in reasons.items())
              + f"; of {len(ring)} tracks using the ring {len(off_ring)} ({100 * len(off_ring) / max(len(ring), 1):.1f} %)")
        if steps:
            print("  steps not in the map: " + ", ".join(f"{k} x{v}" for k, v in steps.most_common(8)))
        print(f"  geometric steps: {len(geometric)} tracks"
              + (": " + ", ".join(f"{k} x{v}" for k, v in geo_steps.most_common(8)) if geometric else ""))
        print(f"  lane changes: {len(changing)} tracks, {sum(len(mt.lane_changes) for mt in changing)} changes")
        if args.plot:
            print(f"  wrote {plot(sc, args.plot / f'matching_{name}.png')}")


def plot(sc, path: Path) -> Path:
    from roundabout_env.plotting import draw_map, figure, save_figure
    fig, ax = figure(figsize=(12, 9))
    draw_map(ax, sc.map)
    for f in sc.files:
        for t, mt in zip(f.tracks, f.matches):
            if not mt.follows_graph:
                ax.plot(*t.xy.T, color="tab:red", lw=0.6, alpha=0.7)
            elif mt.lane_changes:
                ax.plot(*t.xy.T, color="tab:blue", lw=0.6, alpha=0.7)
                ax.plot(*t.xy[[k for k, _, _ in mt.lane_changes]].T, "o", color="tab:blue", ms=3)
    ax.set_title(f"{sc.name}: leaving the graph (red), changing lanes (blue)")
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path)


if __name__ == "__main__":
    main()
