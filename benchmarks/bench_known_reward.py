"""Known-reward recovery on sample sets of the embedded synthetic roundabout (prints the figures).

    python benchmarks/bench_known_reward.py [--seeds 5] [--demos 100] [--fisher]

:func:`known_reward` is also the known-reward column of ``bench_ablations.py`` (any sampler config). ``--fisher``
also prints the recovery's angle error predicted by the Fisher information of theta* on the same sets
(:func:`irl.learning.recovery.fisher_information`): a property of the sets, free of the draws' noise that makes
the minimum cosine over a few seeds jump.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from irl.data.demonstrations import load_demonstrations
from irl.learning.recovery import fisher_information, recover
from irl.learning.sample_features import RedistributionConfig, sample_features
from irl.learning.smirl import SMIRLConfig
from irl.sampler import SamplerConfig, sample_split
from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root

THETA = {"NID": [40.0, 10.0, 30.0, 60.0], "ID": [40.0, 10.0, 30.0, 60.0, 20.0, 50.0]}


def known_reward(kind: str, seeds: int, n_demos: int = 100, sampler: SamplerConfig | None = None,
                 redistribution: RedistributionConfig | None = None, smirl: SMIRLConfig = SMIRLConfig(l1=0.0),
                 workers: int | None = None) -> dict:
    """Recovery of THETA[kind] from ``n_demos`` Boltzmann demonstrations on the synthetic sets, seeds 0..seeds-1."""
    demos = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, kind, progress=False).demos
    t0 = time.perf_counter()
    sf = sample_features(demos, sample_split(demos, sampler, workers=workers, progress=False),
                         redistribution=redistribution or RedistributionConfig())
    t_prep = time.perf_counter() - t0
    rows = [recover(sf, THETA[kind], n_demos, seed, smirl) for seed in range(seeds)]
    return {"cosine": np.array([r["cosine"] for r in rows]), "scale_ratio": np.array([r["scale_ratio"] for r in rows]),
            "fisher": fisher_information(sf, THETA[kind], n_demos),
            "theta0": rows[0]["theta"], "fit_s": float(np.mean([r["seconds"] for r in rows])), "prep_s": t_prep,
            "n_sets": len(demos), "n_samples": sf.f_samples.shape[1], "names": sf.names}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--demos", type=int, default=100)
    ap.add_argument("--fisher", action="store_true", help="also the angle error the Fisher information predicts")
    args = ap.parse_args()
    for kind in ("NID", "ID"):
        r = known_reward(kind, args.seeds, args.demos)
        cos, ratio = r["cosine"], r["scale_ratio"]
        print(f"{kind}: {r['n_sets']} sample sets x {r['n_samples']} samples, {args.demos} drawn demos, "
              f"theta* = {THETA[kind]} ({', '.join(r['names'])})")
        print(f"  cosine min/mean {cos.min():.4f}/{cos.mean():.4f}; scale ratio min/mean/max "
              f"{ratio.min():.3f}/{ratio.mean():.3f}/{ratio.max():.3f}; fit {r['fit_s'] * 1e3:.0f} ms; "
              f"sampling + features {r['prep_s']:.1f} s")
        print(f"  seed 0: theta = {np.round(r['theta0'], 2).tolist()}")
        if args.fisher:
            fi, angles = r["fisher"], np.arccos(np.clip(cos, -1.0, 1.0))
            print(f"  Fisher information: predicted rms angle error {fi['angle_rms']:.4f} rad (1 - cosine about "
                  f"{fi['angle_rms'] ** 2 / 2:.4f}; measured rms over the seeds {np.sqrt(np.mean(angles ** 2)):.4f}); "
                  f"least-informed direction {np.round(fi['worst'], 2).tolist()}, sd {fi['angle_worst']:.4f} rad")


if __name__ == "__main__":
    main()
