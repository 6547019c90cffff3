"""Time CIOC and Opt-IRL on the paper's training splits (SR NID, 80 demonstrations; FT ID, 150) and print
what each fit produced: wall time, iterations, finiteness, weights, CIOC's theta_r and counts.

    SMIRL_CACHE=/tmp/cache-x PYTHONPATH=$PWD nice -n 5 python benchmarks/bench_baselines.py \
        --root ../shared/interaction --kinds NID,ID --methods CIOC,Opt-IRL --out results/bench_baselines.json

Sampling (needed only to build the TrainingData the seam requires) is cached on disk and not timed.

``--score``: also fit SMIRL and score every method on the test split's samples (the runner's ``score``: the
same samples for all), with win counts, and each baseline's own forward-optimised prediction (its MED).
``--rewards-from FILE``: take the weights of a previous run's JSON instead of fitting again.

``--known-reward 40,10,30,60``: instead of the recorded drives, train on trajectories drawn Boltzmann-rationally
from each demonstration's sample set for that theta* (as irl.learning.recovery does for SMIRL) and print the
cosine between the learned and the true weights (both expressed on the samples' scales). ``--synthetic``: on
the embedded synthetic roundabout instead of --root (every demonstration, both splits), with the theta* of
benchmarks/bench_known_reward.py when --known-reward is not given:

    SMIRL_CACHE=/tmp/cache-x PYTHONPATH=$PWD python benchmarks/bench_baselines.py --synthetic --kinds NID
"""
from __future__ import annotations

import argparse
import os
import json
import time
from pathlib import Path

import numpy as np

from irl.data.demonstrations import load_demonstrations
from irl.evaluation.experiments import score
from irl.evaluation.metrics import trajectory_errors, win_counts
from irl.learning.recovery import draw_demonstrations
from irl.learning.sample_features import sample_features
from irl.learning.trainer import TrainingData, available_methods, for_protocol, make_trainer, predicts
from irl.model.reward import LinearReward, json_default
from irl.results import start_run, write_result
from roundabout_env.dataset import InteractionDataset
from irl.sampler import sample_split
from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root

from bench_known_reward import THETA   # the known reward's theta* (benchmarks/ is this script's path)

SEEN = {"NID": "DR_USA_Roundabout_SR", "ID": "DR_USA_Roundabout_FT"}
SAMPLE_FREE = {"CIOC", "Opt-IRL", "GCL"}   # methods whose fits read no sample set


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="../shared/interaction")
    p.add_argument("--kinds", default="NID,ID")
    p.add_argument("--methods", default="CIOC,Opt-IRL")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    p.add_argument("--known-reward", default=None, metavar="THETA", help="comma-separated theta* (one per feature)")
    p.add_argument("--limit", type=int, default=None, help="only the first this many training demonstrations")
    p.add_argument("--score", action="store_true", help="also fit SMIRL and score all on the test split")
    p.add_argument("--rewards-from", type=Path, default=None, help="weights of a previous run (its --out JSON)")
    p.add_argument("--synthetic", action="store_true", help="known-reward check on the synthetic roundabout")
    p.add_argument("--draw-seed", type=int, default=0, help="seed of the Boltzmann draws (--known-reward)")
    p.add_argument("--json-dir", type=Path, default=None,
                   help="also write the fits table as a result file here (baseline_fits_<kinds>.json), after every fit")
    args = p.parse_args()
    args.code_run = start_run(["benchmarks/bench_baselines.py", "baselines"])   # the registry loads them by name
    if not {"CIOC", "Opt-IRL"} <= set(available_methods()):   # entry points missing: not installed from here
        import baselines
        baselines.register()
    results = {}
    for kind in [k.strip() for k in args.kinds.split(",") if k.strip()]:
        scenario = SYNTHETIC_SCENARIO if args.synthetic else SEEN[kind]
        dataset = InteractionDataset(default_root() if args.synthetic else args.root)
        if args.synthetic:
            demos = load_demonstrations(dataset, scenario, kind, progress=False).demos[:args.limit]
        else:
            demos = load_demonstrations(dataset, scenario, kind, progress=False).split("train")[:args.limit]
        methods = {m.strip() for m in args.methods.split(",") if m.strip()}
        if methods <= SAMPLE_FREE and not (args.score or args.known_reward or args.synthetic):
            # their fits read no sample set; GCL's validation curve reads the "val" fold's
            wanted = [d for d in demos if d.fold == "val"] if "GCL" in methods else []
            sets = {d.key: None for d in demos} | (sample_split(wanted, workers=args.workers, progress=True)
                                                   if wanted else {})
        else:
            sets = sample_split(demos, workers=args.workers, progress=True)
        truth = None
        theta_text = args.known_reward or (",".join(map(str, THETA[kind])) if args.synthetic else None)
        if theta_text:
            demos, truth, sample_scales = drawn_demonstrations(demos, sets, theta_text, args.draw_seed)
        data = TrainingData.of(demos, sets, road_maps={scenario: dataset.load_map(scenario)})
        rewards = {}
        previous = json.loads(args.rewards_from.read_text()) if args.rewards_from else {}
        for method in [m.strip() for m in args.methods.split(",") if m.strip()]:
            if f"{kind}/{method}" in previous:
                rewards[method] = LinearReward(data.names, [previous[f"{kind}/{method}"]["theta"][n] for n in data.names],
                                               data.scales, {"method": method, "from": str(args.rewards_from)})
                continue
            t0, c0 = time.perf_counter(), time.process_time()
            reward, history = make_trainer(method).fit(data)
            seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
            rewards[method] = reward
            linear = hasattr(reward, "theta_array")   # GCL's reward is a network
            theta = reward.theta_array if linear else np.zeros(0)
            info = {k: v for k, v in history.info.items() if k not in ("config", "unevaluated", "validation_keys")}
            row = {"kind": kind, "method": method, "n_train": len(demos), "seconds": seconds, "cpu_seconds": cpu,
                   "iterations": history.iterations, "evaluations": history.n_evaluations,
                   "converged": history.converged, "message": history.message, "hit_cap": history.hit_cap,
                   "n_dropped": history.n_dropped, "status": history.status,
                   "finite": bool(np.isfinite(theta).all()), "theta": dict(zip(reward.names, theta.tolist())),
                   "normalized_weights": reward.normalized_weights() if linear else {}, "info": info,
                   "unevaluated": history.info.get("unevaluated", {})}
            if truth is not None:   # the learned weights on the samples' scales, against theta*
                w = theta / reward.scales_array * sample_scales
                row["cosine_to_theta_star"] = float(w @ truth / (np.linalg.norm(w) * np.linalg.norm(truth) + 1e-300))
                print(f"   known reward {truth.tolist()}: cosine {row['cosine_to_theta_star']:.3f}")
            results[f"{kind}/{method}"] = row
            print(f"{kind} {method}: {len(demos)} training demonstrations, {seconds:.1f} s wall, {cpu:.1f} s CPU "
                  f"(load average {os.getloadavg()[0]:.1f} at the end), "
                  f"{history.iterations} iterations, {history.n_evaluations} "
                  f"evaluations, converged={history.converged} ({history.message}), finite={row['finite']}")
            if method == "CIOC":
                print(f"   CIOC: {info['outer_iterations']} outer loops, theta_r {info['theta_r']:.3g} "
                      f"(stalled={info['theta_r_stalled']}), regularisation needed by {info['needed_regularisation']}"
                      f"/{info['n_evaluated']} at theta0 and {info['not_pd_at_final_theta_without_reg']} at the final "
                      f"theta, unevaluable {info['n_unevaluated']}")
            if row["unevaluated"]:
                reasons = {}
                for why in row["unevaluated"].values():
                    reasons[why] = reasons.get(why, 0) + 1
                print(f"   unevaluable demonstrations: {len(row['unevaluated'])} ({reasons})")
            if linear:
                print("   weights (a_lon = 1, or the largest where a_lon's is 0):",
                      {k: round(v, 4) for k, v in row["normalized_weights"].items()})
                print("   theta (raw):", row["theta"])
            print("   info:", json.dumps(info, default=json_default)[:2000])
            if args.json_dir:   # after every fit: a long run stopped early keeps what it measured
                write_fits(args, results)
        if args.score:
            results[f"{kind}/scores"] = score_on_test(args, kind, data, rewards)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2, default=json_default))


def write_fits(args, results: dict) -> None:
    """The fits table as a result file (``baseline_fits``, or ``baseline_fits_synthetic``)."""
    rows = []
    for r in (r for r in results.values() if "method" in r):
        detail = (f"theta_r {r['info']['theta_r']:.2g}" if r["method"] == "CIOC" else
                  f"validation gap {r['info']['best_gap']:.3g}" if r["method"] == "Opt-IRL" else
                  f"{r['info'].get('timesteps', '')} env steps, best iteration {r['info'].get('best_iteration')}"
                  if r["method"] == "GCL" else "")
        weights = ", ".join(f"{k} {v:.3g}" for k, v in r["normalized_weights"].items())
        rows.append([r["kind"], r["method"], str(r["n_train"]), str(r["n_dropped"]), r["status"],
                     str(r["iterations"]), f"{r['seconds']:.1f}", f"{r['cpu_seconds']:.1f}", detail, weights])
    loads = "machine shared with other jobs (load average %.1f at the end)" % os.getloadavg()[0]
    name = "baseline_fits_" + ("synthetic_" if args.synthetic else "") + "_".join(
        k.strip() for k in args.kinds.split(",") if k.strip())
    path = write_result(name, {"fits": {
        "columns": ["kind", "method", "training demonstrations", "dropped", "status", "iterations", "wall s",
                    "CPU s", "criterion", "weights (a_lon = 1; the largest = 1 where a_lon's is 0)"],
        "rows": rows, "note": f"one fit per method on the training split; times under load: {loads}"}},
        run=args.code_run,
        data="embedded synthetic roundabout" if args.synthetic else f"{args.root}: SR NID / FT ID training splits",
        seeds=[0], out_dir=args.json_dir)
    print(f"wrote {path}")


def score_on_test(args, kind: str, data: TrainingData, rewards: dict) -> dict:
    """SMIRL fitted beside the given rewards; all scored on the same test samples, and the baselines' own
    predictions."""
    t0 = time.perf_counter()
    rewards = {"SMIRL": make_trainer("SMIRL").fit(data)[0], **rewards}
    smirl_seconds = time.perf_counter() - t0
    test = load_demonstrations(args.root, SEEN[kind], kind, progress=False).split("test")
    sf = sample_features(test, sample_split(test, workers=args.workers, progress=True), data.names, data.redistribution)
    evals = {m: score(r, sf, test, m) for m, r in rewards.items()}
    wins = win_counts(evals)["wins"]
    out = {"smirl_seconds": smirl_seconds, "n_test": len(test)}
    for m, ev in evals.items():
        s = ev.summary()
        out[m] = {"med_best_sample": s["med"], "ade": s["ade"], "log_likelihood": s["log_likelihood"],
                  "wins": wins.get(m), "feature_deviation": s.get("feature_deviation"),
                  "normalized_weights": rewards[m].normalized_weights()}
        trainer = for_protocol(make_trainer(m), "station")   # the sampler's default protocol, as the samples'
        if predicts(trainer):
            med, ade, fde = trajectory_errors([d.xy for d in test], trainer.predict(rewards[m], test))
            out[m]["own_prediction"] = {"med": float(med.mean()), "med_std": float(med.std()),
                                        "ade": float(ade.mean()), "fde": float(fde.mean())}
        print(f"{kind} {m} on {len(test)} test demonstrations: MED (highest-reward sample) "
              f"{s['med']['mean']:.3f} ± {s['med']['std']:.3f}, log-lik {s['log_likelihood']:.1f}, wins {wins.get(m)}"
              + (f", own prediction MED {out[m]['own_prediction']['med']:.3f}" if "own_prediction" in out[m] else ""))
    return out


def drawn_demonstrations(demos, sets, theta_text: str, seed: int = 0):
    """Each demonstration replaced by one of its samples drawn Boltzmann-rationally under theta*
    (irl.learning.recovery.draw_demonstrations, on its scales: the one implementation of the rule)."""
    sf = sample_features(demos, sets)
    theta = np.array([float(t) for t in theta_text.split(",")])
    if len(theta) != len(sf.names):
        raise ValueError(f"--known-reward needs {len(sf.names)} weights ({', '.join(sf.names)}), got {len(theta)}")
    drawn, scales = draw_demonstrations(demos, sf, theta, seed)
    return drawn, theta, scales


if __name__ == "__main__":
    main()
