"""Known-reward recovery on sample sets of the embedded synthetic roundabout (prints the figures).

    python benchmarks/bench_known_reward.py [--seeds 5]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from irl.data.demonstrations import load_demonstrations
from irl.learning.recovery import recover
from irl.learning.sample_features import sample_features
from irl.sampler import sample_split
from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root

THETA = {"NID": [40.0, 10.0, 30.0, 60.0], "ID": [40.0, 10.0, 30.0, 60.0, 20.0, 50.0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--demos", type=int, default=100)
    args = ap.parse_args()
    for kind in ("NID", "ID"):
        demos = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, kind, progress=False).demos
        t0 = time.perf_counter()
        sf = sample_features(demos, sample_split(demos, progress=False))
        t_prep = time.perf_counter() - t0
        rows = [recover(sf, THETA[kind], args.demos, seed) for seed in range(args.seeds)]
        cos = np.array([r["cosine"] for r in rows])
        ratio = np.array([r["scale_ratio"] for r in rows])
        print(f"{kind}: {len(demos)} sample sets x {sf.f_samples.shape[1]} samples, {args.demos} drawn demos, "
              f"theta* = {THETA[kind]} ({', '.join(sf.names)})")
        print(f"  cosine min/mean {cos.min():.4f}/{cos.mean():.4f}; scale ratio min/mean/max "
              f"{ratio.min():.3f}/{ratio.mean():.3f}/{ratio.max():.3f}; fit {np.mean([r['seconds'] for r in rows]) * 1e3:.0f} ms; "
              f"sampling + features {t_prep:.1f} s")
        print(f"  seed 0: theta = {np.round(rows[0]['theta'], 2).tolist()}")


if __name__ == "__main__":
    main()
