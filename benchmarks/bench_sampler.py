"""Sampler throughput and coverage.

    PYTHONPATH=$PWD python benchmarks/bench_sampler.py                 # hand-built demonstrations
    PYTHONPATH=$PWD python benchmarks/bench_sampler.py --real [ROOT]   # SR NID and FT ID training splits

Prints trajectories/s, the time per demonstration, the time of a whole split in a process pool
(uncached), and the coverage: for each demonstration the distance to its closest sample as the
paper's MED (||P_gt - P||_F / N) and as ADE (mean per-frame distance, m), and the count left after
re-distribution (on simple kinematic stand-in features: the real features live in irl.features).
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

from irl.redistribution import redistribute
from irl.sampler import SamplerConfig, sample, sample_split
from roundabout_env.kinematics import DT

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


def real_splits(root: str) -> dict[str, list]:
    from irl.demonstrations import load_demonstrations
    nid = load_demonstrations(root, "DR_USA_Roundabout_SR", "NID", progress=False).split("train")
    idd = load_demonstrations(root, "DR_USA_Roundabout_FT", "ID", progress=False).split("train")
    return {"NID train (SR)": nid, "ID train (FT)": idd}


def stand_in_features(ss) -> np.ndarray:
    """Mean squares of speed, acceleration and jerk of each sample (for the re-distribution count only)."""
    j = np.diff(ss.accel, axis=1) / DT
    return np.c_[(ss.speed ** 2).mean(1), (ss.accel ** 2).mean(1), (j ** 2).mean(1)]


def coverage(demo, ss) -> tuple[float, float]:
    d = ss.xy - demo.xy[None]
    med = np.sqrt((d ** 2).sum((1, 2))) / demo.n
    ade = np.hypot(d[..., 0], d[..., 1]).mean(1)
    return float(med.min()), float(ade.min())


def report(name: str, demos: list, cfg: SamplerConfig, workers: int) -> None:
    t0 = time.perf_counter()
    sets, times = [], []
    for d in demos:
        t = time.perf_counter()
        sets.append(sample(d, cfg, rng=0))
        times.append(time.perf_counter() - t)
    serial = time.perf_counter() - t0
    K = np.array([len(s) for s in sets])
    cov = np.array([coverage(d, s) for d, s in zip(demos, sets)])
    rng = np.random.default_rng(0)
    kept = [len(np.unique(redistribute(stand_in_features(s), 500, rng, bins=4))) if len(s) else 0 for s in sets]
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        sample_split(demos, cfg, seed=0, workers=workers, cache=tmp, progress=False)
        pooled = time.perf_counter() - t
    dec = {}
    for s in sets:
        for k, c in zip(*np.unique(s.decision, return_counts=True)):
            dec[str(k)] = dec.get(str(k), 0) + int(c)
    print(f"\n{name}: {len(demos)} demos, N {min(d.n for d in demos)}-{max(d.n for d in demos)} frames")
    print(f"  samples/demo: min {K.min()} median {int(np.median(K))} max {K.max()}; decisions {dec}")
    print(f"  serial: {serial:.2f} s, {K.sum() / serial:,.0f} trajectories/s, per demo median "
          f"{1e3 * np.median(times):.0f} ms (max {1e3 * max(times):.0f} ms)")
    print(f"  split in a pool of {workers}: {pooled:.2f} s (uncached)")
    print(f"  coverage (closest sample): MED mean {cov[:, 0].mean():.4f} median {np.median(cov[:, 0]):.4f} "
          f"max {cov[:, 0].max():.4f}; ADE mean {cov[:, 1].mean():.3f} m median {np.median(cov[:, 1]):.3f} m "
          f"max {cov[:, 1].max():.3f} m")
    print(f"  distinct samples after re-distribution to 500 (stand-in features, 4 bins): "
          f"min {min(kept)} median {int(np.median(kept))}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real", nargs="?", const=str(HERE.parent.parent / "shared" / "interaction"), default=None,
                    help="dataset root (default ../shared/interaction)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    cfg = SamplerConfig()
    report("hand-built", hand_built(), cfg, args.workers)
    if args.real:
        if not Path(args.real).is_dir():
            sys.exit(f"dataset root not found: {args.real}")
        for name, demos in real_splits(args.real).items():
            report(name, demos, cfg, args.workers)


if __name__ == "__main__":
    main()
