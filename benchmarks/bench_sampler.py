"""Sampler throughput and coverage.

    PYTHONPATH=$PWD python benchmarks/bench_sampler.py                 # hand-built demonstrations
    PYTHONPATH=$PWD python benchmarks/bench_sampler.py --real [ROOT]   # SR NID and FT ID training splits
    PYTHONPATH=$PWD python benchmarks/bench_sampler.py --real --cpu    # CPU-s per set, one process, per protocol

Prints trajectories/s, the time per demonstration, the time of a whole split in a process pool
(uncached), and the figures of ``smirl sample``: coverage (closest sample as the paper's MED
||P_gt - P||_F / N and as ADE in m), independent feasibility, the share of demonstrations inside
their samples' feature range, and the distinct samples left after re-distribution to 500.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")   # one BLAS thread per process: the pool parallelises
import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from irl.sampler import SamplerConfig, sample_split

HERE = Path(__file__).resolve().parent


def hand_built(n_demos: int = 12) -> list:
    """Straight-road demonstrations at several speeds and lengths, some with a parked car."""
    sys.path.insert(0, str(HERE.parent / "tests"))
    from test_sampler import make_agents, make_demo, straight_ref
    rng = np.random.default_rng(0)
    demos = []
    for i in range(n_demos):
        n = int(rng.integers(130, 230))
        agents = make_agents(np.tile([70.0, -2.2], (1, n, 1)), n=n) if i % 3 == 0 else None
        demos.append(make_demo(n=n, v=float(rng.uniform(4, 10)), ref=straight_ref(half=3.5 if i % 3 == 0 else 1.75),
                               agents=agents, key=f"syn/{i:03d}/1"))
    return demos


def real_splits(root: str, splits=("train", "test")) -> dict[str, list]:
    from irl.data.demonstrations import load_demonstrations
    nid = load_demonstrations(root, "DR_USA_Roundabout_SR", "NID", progress=False)
    idd = load_demonstrations(root, "DR_USA_Roundabout_FT", "ID", progress=False)
    return {f"{k} {s} ({sc})": ds.split(s) for k, sc, ds in (("NID", "SR", nid), ("ID", "FT", idd)) for s in splits}


def coverage(demo, ss) -> tuple[float, float]:
    from irl.commands.sample import closest_sample
    return closest_sample(demo, ss)[1:]


def report(name: str, demos: list, cfg: SamplerConfig, workers: int) -> None:
    """The figures of ``smirl sample`` for one split, sampled uncached in a pool of ``workers``."""
    from irl.commands.sample import coverage_figures, diversity_figures
    from irl.sampler.feasibility import feasibility_figures
    from irl.learning.redistribution import DEFAULT_BINS, redistribute_sets
    from irl.learning.sample_features import set_features
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        sets = sample_split(demos, cfg, seed=0, workers=workers, cache=tmp, progress=False)
        wall = time.perf_counter() - t
    K = np.array([len(sets[d.key]) for d in demos])
    cov = coverage_figures(demos, sets)
    feas = feasibility_figures(demos, sets, cfg)
    feats = set_features(demos, sets)
    div = diversity_figures(demos, feats)
    idx = redistribute_sets(demos, feats, n_out=500, bins=DEFAULT_BINS, seed=0)
    kept = np.array([len(np.unique(i)) for i in idx.values()])
    fmt = lambda d, p=3: f"mean {d['mean']:.{p}f} median {d['median']:.{p}f} p90 {d['p90']:.{p}f} max {d['max']:.{p}f}"
    print(f"\n{name}: {len(demos)} demos, N {min(d.n for d in demos)}-{max(d.n for d in demos)} frames")
    print(f"  pool of {workers}: {wall:.1f} s uncached, {K.sum() / wall:,.0f} trajectories/s; "
          f"samples/demo min {K.min()} median {int(np.median(K))} max {K.max()}")
    print(f"  coverage MED {fmt(cov['med'])}; ADE {fmt(cov['ade_m'], 2)} m")
    print(f"  feasibility (independent): limits {100 * feas['share_limits']:.2f} %, collision-free "
          f"{100 * feas['share_collision_free']:.2f} %, all {100 * feas['share_all']:.2f} %")
    print(f"  demonstration inside its samples' feature range: all {100 * div['share_inside_all']:.0f} %; "
          + ", ".join(f"{n} {100 * v:.0f} %" for n, v in div["share_inside"].items()))
    print(f"  re-distribution to 500 ({DEFAULT_BINS} bins/feature): distinct min {kept.min()} median "
          f"{int(np.median(kept))} max {kept.max()}")


def cpu_per_set(name: str, demos: list) -> None:
    """CPU seconds per set in this process, uncached: each protocol sampled alone, then both protocols of each
    demonstration at once (``sample_protocols``: what a ``smirl compare`` worker does)."""
    from irl.sampler.kernels import warm
    from irl.sampler.split import demo_seed
    from irl.sampler.steps import sample, sample_protocols
    warm()
    configs = [SamplerConfig(goal=g) for g in ("station", "free")]
    alone = []
    for cfg in configs:
        t = time.process_time()
        for d in demos:
            sample(d, cfg, demo_seed(0, d.key))
        alone.append(time.process_time() - t)
    t = time.process_time()
    for d in demos:
        sample_protocols(d, configs, demo_seed(0, d.key))
    both = time.process_time() - t
    ms = lambda x: 1000 * x / len(demos)   # noqa: E731
    print(f"{name}: {len(demos)} demos, CPU ms per set: station alone {ms(alone[0]):.0f}, free alone "
          f"{ms(alone[1]):.0f}; both at once {ms(both) / 2:.0f} per set ({both:.1f} CPU-s for the {2 * len(demos)} "
          f"sets, {sum(alone):.1f} alone); load {os.getloadavg()[0]:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real", nargs="?", const=str(HERE.parent.parent / "shared" / "interaction"), default=None,
                    help="dataset root (default ../shared/interaction)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cpu", action="store_true", help="CPU seconds per set per protocol, one process")
    args = ap.parse_args()
    cfg = SamplerConfig()
    if args.real is None:
        report("hand-built", hand_built(), cfg, args.workers)
        return
    if not Path(args.real).is_dir():
        print(f"skipped: dataset root {args.real} not found")
        return
    for name, demos in real_splits(args.real).items():
        if args.cpu:
            cpu_per_set(name, demos)
        else:
            report(name, demos, cfg, args.workers)


if __name__ == "__main__":
    main()
