"""Time CIOC and Opt-IRL on the paper's training splits (SR NID, 80 demonstrations; FT ID, 150) and print
what each fit produced: wall time, iterations, finiteness, weights, CIOC's theta_r and counts.

    SMIRL_CACHE=/tmp/cache-x PYTHONPATH=$PWD nice -n 5 python benchmarks/bench_baselines.py \
        --root ../shared/interaction --kinds NID,ID --methods CIOC,Opt-IRL --out results/bench_baselines.json

Sampling (needed only to build the TrainingData the seam requires) is cached on disk and not timed.

``--known-reward 40,10,30,60``: instead of the recorded drives, train on trajectories drawn Boltzmann-rationally
from each demonstration's sample set for that theta* (as irl.learning.recovery does for SMIRL) and print the
cosine between the learned and the true weights (both expressed on the samples' scales).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from irl.data.demonstrations import load_demonstrations
from irl.learning.sample_features import sample_features
from irl.learning.trainer import TrainingData, available_methods, make_trainer
from irl.model.reward import json_default
from irl.sampler import sample_split

SEEN = {"NID": "DR_USA_Roundabout_SR", "ID": "DR_USA_Roundabout_FT"}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="../shared/interaction")
    p.add_argument("--kinds", default="NID,ID")
    p.add_argument("--methods", default="CIOC,Opt-IRL")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    p.add_argument("--known-reward", default=None, metavar="THETA", help="comma-separated theta* (one per feature)")
    p.add_argument("--limit", type=int, default=None, help="only the first this many training demonstrations")
    args = p.parse_args()
    if not {"CIOC", "Opt-IRL"} <= set(available_methods()):   # entry points missing: not installed from here
        import baselines
        baselines.register()
    results = {}
    for kind in [k.strip() for k in args.kinds.split(",") if k.strip()]:
        demos = load_demonstrations(args.root, SEEN[kind], kind, progress=False).split("train")[:args.limit]
        sets = sample_split(demos, workers=args.workers, progress=True)
        truth = None
        if args.known_reward:
            demos, truth, sample_scales = drawn_demonstrations(demos, sets, args.known_reward)
        data = TrainingData.of(demos, sets)
        for method in [m.strip() for m in args.methods.split(",") if m.strip()]:
            t0, c0 = time.perf_counter(), time.process_time()
            reward, history = make_trainer(method).fit(data)
            seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
            theta = reward.theta_array
            info = {k: v for k, v in history.info.items() if k not in ("config", "unevaluated")}
            row = {"kind": kind, "method": method, "n_train": len(demos), "seconds": seconds, "cpu_seconds": cpu,
                   "iterations": history.iterations, "evaluations": history.n_evaluations,
                   "converged": history.converged, "message": history.message,
                   "finite": bool(np.isfinite(theta).all()), "theta": dict(zip(reward.names, theta.tolist())),
                   "normalized_weights": reward.normalized_weights(), "info": info,
                   "unevaluated": history.info.get("unevaluated", {})}
            if truth is not None:   # the learned weights on the samples' scales, against theta*
                w = theta / reward.scales_array * sample_scales
                row["cosine_to_theta_star"] = float(w @ truth / (np.linalg.norm(w) * np.linalg.norm(truth) + 1e-300))
                print(f"   known reward {truth.tolist()}: cosine {row['cosine_to_theta_star']:.3f}")
            results[f"{kind}/{method}"] = row
            print(f"{kind} {method}: {seconds:.1f} s wall ({cpu:.1f} s CPU of this process on a shared machine), "
                  f"{history.iterations} iterations, {history.n_evaluations} "
                  f"evaluations, converged={history.converged} ({history.message}), finite={row['finite']}")
            print("   weights (a_lon = 1):", {k: round(v, 4) for k, v in row["normalized_weights"].items()})
            print("   info:", json.dumps(info, default=json_default))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2, default=json_default))


def drawn_demonstrations(demos, sets, theta_text: str, seed: int = 0):
    """Each demonstration replaced by one of its samples drawn with probability ~ exp(-theta* . f / scale)."""
    sf = sample_features(demos, sets)
    theta = np.array([float(t) for t in theta_text.split(",")])
    if len(theta) != len(sf.names):
        raise ValueError(f"--known-reward needs {len(sf.names)} weights ({', '.join(sf.names)}), got {len(theta)}")
    scales = np.nanmax(sf.f_samples.reshape(-1, len(sf.names)), axis=0)
    rng = np.random.default_rng(seed)
    drawn = []
    for i, d in enumerate(demos):
        valid = np.flatnonzero(sf.mask[i])
        r = -(sf.f_samples[i, valid] / scales) @ theta
        p = np.exp(r - r.max())
        drawn.append(dataclasses.replace(d, xy=sf.xy_samples[i][rng.choice(valid, p=p / p.sum())]))
    return drawn, theta, scales


if __name__ == "__main__":
    main()
