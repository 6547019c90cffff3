"""The features of fresh sample sets as the sampling workers compute them (``remember_features`` ->
``feature_array`` on numpy): milliseconds and CPU milliseconds per set, best and median of ``--repeat`` passes
over the sets of ``--demos`` SR NID training demonstrations (one sample set each, seed 0).

    OMP_NUM_THREADS=1 PYTHONPATH=$PWD python benchmarks/bench_features.py [--demos 8] [--repeat 7]
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")   # as in the sampling workers: one BLAS thread per process
import argparse
import statistics
import time

from irl.data.demonstrations import load_demonstrations
from irl.learning.sample_features import default_names
from irl.sampler import SamplerConfig, sample
from roundabout_env.features import FeatureContext, feature_array


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default="../shared/interaction")
    ap.add_argument("--location", default="DR_USA_Roundabout_SR")
    ap.add_argument("--demos", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    ds = load_demonstrations(args.data_root, args.location, "NID", progress=False)
    demos = ds.split("train")[: args.demos]
    names = tuple(default_names(demos))
    jobs = [(s.positions(), FeatureContext.of(d)) for d in demos for s in [sample(d, SamplerConfig(), 0)]]
    print(f"{len(jobs)} sets, K = {[len(xy) for xy, _ in jobs]}, N = {[xy.shape[1] for xy, _ in jobs]}, "
          f"features {names}")
    for xy, ctx in jobs:   # warm-up: compiled kernels and cached operators
        feature_array(xy, ctx, names)
    wall, cpu = [], []
    for _ in range(args.repeat):
        t, c = time.perf_counter(), time.process_time()
        for xy, ctx in jobs:
            feature_array(xy, ctx, names)
        wall.append((time.perf_counter() - t) / len(jobs) * 1e3)
        cpu.append((time.process_time() - c) / len(jobs) * 1e3)
    print(f"ms per set: wall best {min(wall):.2f} median {statistics.median(wall):.2f}, "
          f"CPU best {min(cpu):.2f} median {statistics.median(cpu):.2f} (load average {os.getloadavg()[0]:.2f})")


if __name__ == "__main__":
    main()
