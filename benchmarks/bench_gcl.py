"""GCL on the shared training splits (SR NID, FT ID): the fit's wall and CPU time, and the test MEDs (the
highest-reward sample under each sampler protocol, and GCL's own policy rollout), log-likelihoods.

    nice -n 10 python benchmarks/bench_gcl.py --data-root ../shared/interaction [--kinds NID,ID] [--timesteps N]

GCL's fit reads no sample set (``GCL.uses_samples = False``): it is fitted once per kind, on the paper
protocol's training data (the validation curve reads those samples), and scored on the test samples of
every protocol. The paper's GCL took 40 min (NID) and 30 min (ID). One line per kind; a JSON document with --json.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import time
from pathlib import Path

SPLITS = {"NID": "DR_USA_Roundabout_SR", "ID": "DR_USA_Roundabout_FT"}


def run(kind: str, root: Path, overrides: dict, protocols: list[str], seed: int, out: Path) -> dict:
    from baselines.gcl import cpu_seconds, make_trainer
    from irl.data.demonstrations import load_demonstrations
    from irl.evaluation.experiments import score
    from irl.evaluation.metrics import trajectory_errors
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
    sets = {p: sample_split(train + test if p == protocols[0] else test, SamplerConfig(goal=p), seed=seed,
                            progress=True) for p in protocols}
    t_sampling = time.perf_counter() - t0
    data = TrainingData.of(train, sets[protocols[0]], names, road_maps={scenario: ds.load_map(scenario)}, seed=seed)
    trainer = make_trainer({**overrides, "seed": seed, "figure": str(out / f"gcl_curves_{kind}.png")})
    t0, c0 = time.perf_counter(), cpu_seconds()
    reward, history = trainer.fit(data)
    t_fit, c_fit = time.perf_counter() - t0, cpu_seconds() - c0
    reward.save(out / f"gcl_{kind}.json")
    rollout_med = trajectory_errors([d.xy for d in test], trainer.predict(reward, test))[0]
    res = {"kind": kind, "scenario": scenario, "n_train": len(train), "n_test": len(test),
           "n_fit": history.info["n_fit"], "n_val": len(history.info["validation_keys"]),
           "sampling_seconds": t_sampling, "fit_seconds": t_fit, "fit_cpu_seconds": c_fit,
           "iterations": history.iterations, "timesteps": history.info["timesteps"],
           **{k: history.info[k] for k in ("policy_seconds", "cost_seconds", "warm_start_seconds",
                                            "validation_seconds")},
           "test_med_policy_rollout": float(rollout_med.mean()), "test_med_policy_rollout_std": float(rollout_med.std()),
           "final_ess": float(history.curves["ess"][-1]), "val_med_last": float(history.curves["val_med"][-1]),
           "val_rollout_med": history.info.get("val_rollout_med"), "protocols": {}}
    for p in protocols:
        sf = sample_features(test, sets[p], names, RedistributionConfig())
        by_key = {d.key: d for d in test}
        ev = score(reward, sf, [by_key[k] for k in sf.keys], "GCL")   # the runner's scoring: every method's samples
        res["protocols"][p] = {"test_med": float(ev.med.mean()), "test_med_std": float(ev.med.std()),
                               "test_log_likelihood": float(ev.log_likelihood.sum()), "n_scored": len(sf)}
    res["load_average"] = os.getloadavg()
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-root", default="../shared/interaction")
    ap.add_argument("--kinds", default="NID,ID")
    ap.add_argument("--protocols", default="station,free", help="sampler protocols of the test samples (first: "
                                                                "the training data's)")
    ap.add_argument("--timesteps", type=int, default=None, help="GCL's budget (default: GCLConfig's)")
    ap.add_argument("--n-envs", type=int, default=None, help="default: GCLConfig's")
    ap.add_argument("--vec-env", default=None, choices=("subproc", "dummy"), help="default: GCLConfig's")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/bench_gcl")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    root = Path(args.data_root)
    if not (root / "maps").is_dir():
        raise SystemExit(f"bench_gcl: no INTERACTION data at {root} (expected {root / 'maps'})")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = {k: v for k, v in (("n_envs", args.n_envs), ("vec_env", args.vec_env),
                                   ("total_timesteps", args.timesteps)) if v is not None}
    results = []
    for kind in args.kinds.split(","):
        r = run(kind, root, overrides, args.protocols.split(","), args.seed, out)
        results.append(r)
        meds = "; ".join(f"test MED of the highest-reward sample, {p} protocol {v['test_med']:.3g} ± "
                         f"{v['test_med_std']:.2g}, log-lik {v['test_log_likelihood']:.1f}"
                         for p, v in r["protocols"].items())
        print(f"GCL {kind} on {r['scenario']} ({r['n_fit']} fit + {r['n_val']} val of {r['n_train']} train, "
              f"{r['n_test']} test): fit wall {r['fit_seconds']:.0f} s, CPU {r['fit_cpu_seconds']:.0f} s "
              f"({r['iterations']} iterations, {r['timesteps']} env steps; policy {r['policy_seconds']:.0f} s, "
              f"cost {r['cost_seconds']:.0f} s, warm start {r['warm_start_seconds']:.0f} s, validation "
              f"{r['validation_seconds']:.0f} s); {meds}; test MED of its own policy rollout "
              f"{r['test_med_policy_rollout']:.3g} ± {r['test_med_policy_rollout_std']:.2g}; "
              f"sampling {r['sampling_seconds']:.0f} s; load average {r['load_average'][0]:.1f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
