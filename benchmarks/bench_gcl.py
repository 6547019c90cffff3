"""GCL on the shared training splits (SR NID 80, FT ID 150): wall time of the fit, per iteration, and the
test metrics (MED of the highest-reward sample and of the policy's rollout, log-likelihood on the samples).

    nice -n 5 python benchmarks/bench_gcl.py --data-root ../shared/interaction [--kinds NID,ID] [--timesteps N]

The paper's GCL took 40 min (NID) and 30 min (ID). Prints one line per kind and a JSON document with --json.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import time
from pathlib import Path


SPLITS = {"NID": "DR_USA_Roundabout_SR", "ID": "DR_USA_Roundabout_FT"}


def run(kind: str, root: Path, overrides: dict, seed: int, out: Path) -> dict:
    from baselines.gcl import make_trainer
    from baselines.gcl_policy import predict, rollout_med
    from irl.data.demonstrations import load_demonstrations
    from irl.evaluation.experiments import score
    from irl.learning.sample_features import RedistributionConfig, sample_features
    from irl.learning.trainer import TrainingData
    from irl.sampler import SamplerConfig, sample_split
    from roundabout_env.dataset import InteractionDataset
    from roundabout_env.features import ID_FEATURES, NID_FEATURES
    scenario = SPLITS[kind]
    ds = InteractionDataset(root)
    dset = load_demonstrations(ds, scenario, kind=kind)
    train, test = dset.split("train"), dset.split("test")
    names = ID_FEATURES if kind == "ID" else NID_FEATURES
    t0 = time.perf_counter()
    sets = sample_split(train + test, SamplerConfig(), seed=seed, progress=True)
    t_sampling = time.perf_counter() - t0
    data = TrainingData.of(train, sets, names, road_maps={scenario: ds.load_map(scenario)}, seed=seed)
    trainer = make_trainer({**overrides, "seed": seed, "figure": str(out / f"gcl_curves_{kind}.png")})
    t0 = time.perf_counter()
    reward, history = trainer.fit(data)
    t_fit = time.perf_counter() - t0
    reward.save(out / f"gcl_{kind}.json")
    sf = sample_features(test, sets, names, RedistributionConfig())
    by_key = {d.key: d for d in test}
    demos = [by_key[k] for k in sf.keys]
    ev = score(reward, sf, demos, "GCL")   # the runner's scoring: the same samples as every method
    med_rollout = rollout_med(predict(reward, demos, data.road_maps[scenario]), demos)
    return {"kind": kind, "scenario": scenario, "n_train": len(train), "n_test": len(test),
            "sampling_seconds": t_sampling, "fit_seconds": t_fit, "iterations": history.iterations,
            "seconds_per_iteration": t_fit / history.iterations, "timesteps": history.info["timesteps"],
            "policy_seconds": history.info["policy_seconds"], "cost_seconds": history.info["cost_seconds"],
            "test_med": float(ev.med.mean()), "test_med_std": float(ev.med.std()), "test_ade": float(ev.ade.mean()),
            "test_fde": float(ev.fde.mean()),
            "test_log_likelihood": float(ev.log_likelihood.sum()),
            "test_med_policy_rollout": float(med_rollout.mean()), "test_med_policy_rollout_std": float(med_rollout.std()),
            "final_ess": float(history.curves["ess"][-1]), "val_med_last": float(history.curves["val_med"][-1]),
            "val_rollout_med": history.info.get("val_rollout_med"), "load_average": os.getloadavg()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-root", default="../shared/interaction")
    ap.add_argument("--kinds", default="NID,ID")
    ap.add_argument("--timesteps", type=int, default=None, help="GCL's budget (default: GCLConfig's)")
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--vec-env", default="subproc", choices=("subproc", "dummy"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/bench_gcl")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    root = Path(args.data_root)
    if not (root / "maps").is_dir():
        raise SystemExit(f"bench_gcl: no INTERACTION data at {root} (expected {root / 'maps'})")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = {"n_envs": args.n_envs, "vec_env": args.vec_env}
    if args.timesteps:
        overrides["total_timesteps"] = args.timesteps
    results = []
    for kind in args.kinds.split(","):
        r = run(kind, root, overrides, args.seed, out)
        results.append(r)
        print(f"GCL {kind} on {r['scenario']} ({r['n_train']} train): fit {r['fit_seconds']:.0f} s "
              f"({r['iterations']} iterations, {r['seconds_per_iteration']:.1f} s each, {r['timesteps']} env steps; "
              f"policy {r['policy_seconds']:.0f} s, cost {r['cost_seconds']:.0f} s); test MED {r['test_med']:.3g} "
              f"± {r['test_med_std']:.2g}, policy-rollout MED {r['test_med_policy_rollout']:.3g} ± "
              f"{r['test_med_policy_rollout_std']:.2g}, log-lik {r['test_log_likelihood']:.1f}; "
              f"load average {r['load_average'][0]:.1f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
