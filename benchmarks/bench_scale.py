"""Sampling throughput of the local process pool and of a local Ray instance, and how the cost grows.

    PYTHONPATH=$PWD python benchmarks/bench_scale.py                    # SR's NID training split (real data)
    PYTHONPATH=$PWD python benchmarks/bench_scale.py --data-root synthetic --scenario SMIRL_Synthetic_Roundabout
    PYTHONPATH=$PWD python benchmarks/bench_scale.py --scenario DR_USA_Roundabout_FT --kind ID --limit 80

In one process, back to back (the machine may be shared: the load average is printed beside each
figure), uncached: both executors sample the same demonstrations ``--repeats`` times, alternating,
with Ray's start and its workers' first imports done by a warm-up run before the clock starts;
Ray's overhead is its best time over the pool's best (and the same for the medians). Then the pool samples the first 10, 20, 40, 80
demonstrations, and the time per demonstration shows whether the cost grows linearly. Every Ray run
is checked to give the same samples as the pool.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")   # one BLAS thread per process, as Ray gives its workers
import argparse
import time
from pathlib import Path

import numpy as np

from irl.executor import ExecutorConfig
from irl.sampler import SamplerConfig, sample_split

HERE = Path(__file__).resolve().parent
REAL_ROOT = HERE.parent.parent / "shared" / "interaction"
OVERHEAD_TARGET = 15.0   # % of the pool's time that Ray may add at 2 CPUs (issue 14)


def load(root: str, scenario: str, kind: str, split: str) -> list:
    from irl.data.demonstrations import load_demonstrations
    if root == "synthetic":
        from roundabout_env.synthetic import default_root
        root = default_root()
    return load_demonstrations(root, scenario, kind, progress=False).split(split)


def timed(demos: list, executor: ExecutorConfig) -> tuple[float, dict]:
    t0 = time.perf_counter()
    sets = sample_split(demos, SamplerConfig(), seed=0, cache=False, progress=False, executor=executor)
    return time.perf_counter() - t0, sets


def same(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(
        all(np.array_equal(v, vars(b[k])[n]) if isinstance(v, np.ndarray) else v == vars(b[k])[n]
            for n, v in vars(a[k]).items()) for k in a)


def load_avg() -> str:
    return "load " + "/".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", default=str(REAL_ROOT), help="dataset root, or 'synthetic' (default ../shared/interaction)")
    ap.add_argument("--scenario", default="DR_USA_Roundabout_SR")
    ap.add_argument("--kind", choices=("NID", "ID"), default="NID")
    ap.add_argument("--split", default="train")
    ap.add_argument("--workers", type=int, default=2, help="pool processes = CPUs of the local Ray instance")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--sizes", default="10,20,40,80", help="demonstration counts of the cost growth")
    ap.add_argument("--limit", type=int, default=None, help="only the first N demonstrations of the split")
    args = ap.parse_args()
    if args.data_root != "synthetic" and not Path(args.data_root).is_dir():
        print(f"skipped: dataset root {args.data_root} not found (use --data-root synthetic)")
        return
    demos = load(args.data_root, args.scenario, args.kind, args.split)[:args.limit]
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"{args.kind} {args.split} of {args.scenario}: {len(demos)} demonstrations; {args.workers} workers; "
          f"{os.cpu_count()} CPUs; {load_avg()}")
    pool = ExecutorConfig(workers=args.workers)
    ray_cfg = ExecutorConfig(ray=True, workers=args.workers)

    t0 = time.perf_counter()
    timed(demos[:2 * args.workers], ray_cfg)   # starts the instance and imports the sampler in its workers
    print(f"Ray start and warm-up: {time.perf_counter() - t0:.1f} s (not counted below)")
    times = {"pool": [], "ray": []}
    for r in range(args.repeats):
        for name, cfg in (("pool", pool), ("ray", ray_cfg)):
            wall, sets = timed(demos, cfg)
            times[name].append(wall)
            if name == "pool":
                reference = sets
            else:
                assert same(reference, sets), "Ray's samples differ from the pool's"
            print(f"  run {r + 1} {name:4s}: {wall:6.1f} s  {len(demos) / wall:5.2f} demonstrations/s  ({load_avg()})")
    best = {k: min(v) for k, v in times.items()}   # the run least disturbed by other jobs
    for k in ("pool", "ray"):
        print(f"throughput {k:4s}: {len(demos) / best[k]:.2f} demonstrations/s (best of {args.repeats}; median "
              f"{len(demos) / np.median(times[k]):.2f}), {best[k] * args.workers / len(demos):.2f} core-s per demonstration")
    overhead = 100 * (best['ray'] / best['pool'] - 1)
    print(f"Ray overhead at {args.workers} CPUs: {overhead:+.1f} % best of {args.repeats}, "
          f"{100 * (np.median(times['ray']) / np.median(times['pool']) - 1):+.1f} % median (samples identical to the "
          f"pool's; target ≤ {OVERHEAD_TARGET:.0f} %: {'met' if overhead <= OVERHEAD_TARGET else 'NOT met'})")

    print("cost growth (pool):")
    rows = []
    for n in (s for s in sizes if s <= len(demos)):
        wall = timed(demos[:n], pool)[0]
        rows.append((n, wall))
        print(f"  {n:4d} demonstrations: {wall:6.1f} s  {wall / n:.3f} s/demonstration  ({load_avg()})")
    if len(rows) >= 2:
        n, t = np.array(rows, float).T
        slope, intercept = np.polyfit(n, t, 1)
        worst = np.max(np.abs(t - (slope * n + intercept)) / t)
        print(f"  linear fit: {slope:.3f} s/demonstration + {intercept:.1f} s fixed; largest deviation "
              f"{100 * worst:.0f} % ({'linear' if worst < 0.15 else 'NOT linear'})")
    skipped = [s for s in sizes if s > len(demos)]
    if skipped:
        print(f"  not measured: {skipped} (only {len(demos)} demonstrations)")


if __name__ == "__main__":
    main()
