"""Symmetric tuning: every method's own hyperparameters chosen by the same 5-fold cross-validation over the
TRAINING split (the test split is never read), with the same number of trials per method.

    PYTHONPATH=$PWD python benchmarks/bench_tuning.py --data-root ../shared/interaction [--kinds NID,ID]
        [--methods SMIRL,CIOC,Opt-IRL,GCL] [--cv 5] [--workers 2] [--json-dir results]

SMIRL's sample sets of the training split (the paper's protocol) are drawn once per kind (NID on SR, ID on FT,
as the compare); each trial of each method is fitted on every fold's other k-1 parts through the method seam
and scored on the held-out part exactly as `smirl compare` scores the test split (``run_study``: MED of the
highest-reward sample, log-likelihood at the reward's temperature fitted on the fit folds' sets). The folds are
bench_ablations.py's, so SMIRL's rows are scored on the demonstrations its own ablations used.

The rule that picks a method's values, the same for every method: a trial replaces the defaults when, on
some kind, its paired held-out ΔMED to the defaults has a 95 % bootstrap interval below zero and on no kind one
above zero; among such trials the one with the lowest ΔMED relative to the default's MED summed over the kinds.
Otherwise the defaults stay. The chosen values are what the method's config defaults should be.
"""
from __future__ import annotations

import argparse
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bench_ablations import SCENARIOS, cv_folds
from irl.data.demonstrations import load_demonstrations
from irl.evaluation.experiments import ExperimentConfig, run_study
from irl.evaluation.metrics import log_likelihoods
from irl.evaluation.significance import bootstrap_interval
from irl.learning.trainer import method_factory
from irl.sampler import SamplerConfig, sample_split
from roundabout_env.scenario import load_scenario

CODE = ["benchmarks/bench_tuning.py", "baselines"]   # the registry loads the baselines by name
# The trials of each method, its defaults first: the same number for every method, each a change of the
# hyperparameters its authors name as the main ones (SMIRL: its l1, which its earlier ablations had tuned)
TRIALS: dict[str, list[dict]] = {
    "SMIRL": [{}, {"l1": 0.0}, {"l1": 0.01}],
    "CIOC": [{}, {"reg_floor": 1e-4}, {"reg_floor": 1e-2}],
    "Opt-IRL": [{}, {"learning_rate": 0.1}, {"forward": {"goal_weight": 10.0}}],
    "GCL": [{}, {"hidden": (32, 32), "policy_hidden": (32, 32)}, {"cost_lr": 3e-3, "learning_rate": 1e-3}],
}
QUIET = {"GCL": {"progress": False}}   # run options, not hyperparameters
_JOBS: list[dict] = []   # the jobs the forked workers inherit


def label(overrides: dict) -> str:
    """``"default"`` or the changed values, e.g. ``"forward.goal_weight=10.0"``."""
    flat = lambda d, pre="": [x for k, v in d.items() for x in (flat(v, f"{pre}{k}.") if isinstance(v, dict)
                                                               else [f"{pre}{k}={v}"])]
    return ", ".join(flat(overrides)) or "default"


def run_job(i: int) -> dict:
    """One fit of one trial on one fold, scored on the fold's held-out demonstrations."""
    job = _JOBS[i]
    method, cpu0, t0 = job["method"], time.process_time(), time.perf_counter()
    config = ExperimentConfig(methods=(method,), protocols=("station",), seed=job["seed"],
                              method_configs={method: {**job["overrides"], **QUIET.get(method, {})}})
    res = run_study(job["kind"], job["scenario"], job["fit"], job["held"], {}, config, progress=False,
                    log=lambda s: None, road_maps=job["road_maps"])
    seen, history = res.seen[method], res.histories[method]
    loglik = log_likelihoods(seen.rewards_demo, seen.rewards_samples, res.temperatures[method])
    return {"kind": job["kind"], "method": method, "trial": job["trial"], "keys": list(res.test_keys),
            "med": np.asarray(seen.med, float).tolist(), "loglik": loglik.tolist(), "status": history.status,
            "converged": history.converged, "hit_cap": history.hit_cap, "n_dropped": history.n_dropped,
            "iterations": history.iterations, "cpu_s": time.process_time() - cpu0,
            "wall_s": time.perf_counter() - t0}


def jobs_of(root: str, kinds: list[str], methods: list[str], k: int, seed: int, workers: int | None) -> list[dict]:
    """Every (kind, method, trial, fold) fit, the training sets sampled (and cached) here first."""
    jobs = []
    for kind in kinds:
        sc = load_scenario(root, SCENARIOS[kind], progress=False)
        train = load_demonstrations(sc, sc.name, kind, progress=False).split("train")
        sample_split(train, SamplerConfig(), seed=seed, workers=workers, progress=True)   # the folds read the cache
        for method in methods:
            for trial, over in enumerate(TRIALS[method]):
                jobs += [{"kind": kind, "scenario": sc.name, "method": method, "trial": trial, "overrides": over,
                          "fit": fit, "held": held, "seed": seed, "road_maps": {sc.name: sc.map}}
                         for fit, held in cv_folds(train, k, seed)]
    return jobs


def run_all(jobs: list[dict], workers: int) -> list[dict]:
    """The jobs in forked processes, ``workers`` at a time (each fit runs on one thread), the costliest first."""
    global _JOBS
    for method in {j["method"] for j in jobs}:   # imported before the fork (CIOC and GCL import torch)
        method_factory(method)
    cost = {"GCL": 0, "Opt-IRL": 1, "CIOC": 2, "SMIRL": 3}
    order = sorted(range(len(jobs)), key=lambda i: (cost.get(jobs[i]["method"], 0), jobs[i]["kind"] != "NID"))
    _JOBS, out = jobs, []
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
            futures = [pool.submit(run_job, i) for i in order]
            for f in tqdm(as_completed(futures), total=len(futures), desc="fits", unit="fit"):
                r = f.result()
                out.append(r)
                tqdm.write(f"[{r['kind']}] {r['method']} {label(TRIALS[r['method']][r['trial']])}: held-out MED "
                           f"{np.mean(r['med']):.3f} over {len(r['med'])}, {r['status']}, {r['cpu_s']:.0f} CPU s")
    finally:
        _JOBS = []
    return out


def summarise(fits: list[dict]) -> dict:
    """(kind, method, trial) -> per-demonstration MED and log-likelihood over all folds (sorted by key) and
    the fits' status counts."""
    rows: dict = {}
    for r in fits:
        row = rows.setdefault((r["kind"], r["method"], r["trial"]), {"by_key": {}, "fits": []})
        row["by_key"].update({k: (m, ll) for k, m, ll in zip(r["keys"], r["med"], r["loglik"])})
        row["fits"].append(r)
    for row in rows.values():
        keys = sorted(row["by_key"])
        row["keys"] = keys
        row["med"] = np.array([row["by_key"][k][0] for k in keys])
        row["loglik"] = np.array([row["by_key"][k][1] for k in keys])
    return rows


def paired_delta(row: dict, default: dict) -> tuple[float, tuple[float, float]]:
    """Mean held-out MED difference to the defaults' over the same demonstrations, with its 95 % interval."""
    if row["keys"] != default["keys"]:
        raise ValueError("a trial and its defaults were scored on different demonstrations")
    d = row["med"] - default["med"]
    return float(d.mean()), ((0.0, 0.0) if not d.any() else bootstrap_interval(d))


def choose(rows: dict, method: str, kinds: list[str]) -> int:
    """The trial the module docstring's rule picks (0: the defaults stay)."""
    best, best_score = 0, 0.0
    for trial in range(1, len(TRIALS[method])):
        deltas = {k: paired_delta(rows[k, method, trial], rows[k, method, 0]) for k in kinds}
        better = any(hi < 0 for _, (lo, hi) in deltas.values())
        worse = any(lo > 0 for _, (lo, hi) in deltas.values())
        score = sum(d / rows[k, method, 0]["med"].mean() for k, (d, _) in deltas.items())
        if better and not worse and score < best_score:
            best, best_score = trial, score
    return best


def tables(rows: dict, methods: list[str], kinds: list[str], k: int) -> dict:
    chosen = {m: choose(rows, m, kinds) for m in methods}
    trial_rows = []
    for kind in kinds:
        for m in methods:
            for trial, over in enumerate(TRIALS[m]):
                r, d0 = rows[kind, m, trial], rows[kind, m, 0]
                delta, (lo, hi) = paired_delta(r, d0)
                fits = r["fits"]
                trial_rows.append([kind, m, label(over), f"{r['med'].mean():.4f}",
                                   "" if trial == 0 else f"{delta:+.4f} [{lo:+.4f}, {hi:+.4f}]",
                                   f"{r['loglik'].mean():.3f}",
                                   f"{sum(f['converged'] for f in fits)} / {sum(f['hit_cap'] for f in fits)}",
                                   str(sum(f["n_dropped"] for f in fits)),
                                   f"{np.mean([f['cpu_s'] for f in fits]):.0f}",
                                   "**chosen**" if trial == chosen[m] else ""])
    n = {kind: len(rows[kind, methods[0], 0]["keys"]) for kind in kinds}
    choice_rows = [[m, label(TRIALS[m][chosen[m]]), "yes" if chosen[m] == 0 else "no",
                    str(len(TRIALS[m]))] for m in methods]
    held = ", ".join(f"{kind} {n[kind]}" for kind in kinds)
    return {
        "trials": {"columns": ["kind", "method", "trial", "held-out MED (m)", "ΔMED to the defaults [95 % CI]",
                               "log-lik / demo", "fits converged / hit cap", "dropped", "CPU s per fit", ""],
                   "rows": trial_rows,
                   "note": f"{k}-fold cross-validation over the training split ({held} demonstrations held out once "
                           "each), paper protocol, SMIRL's sample sets, seed 0; ΔMED paired over the same "
                           "demonstrations; log-likelihood at the reward's temperature fitted on the fit folds"},
        "chosen": {"columns": ["method", "chosen values", "defaults kept", "trials"], "rows": choice_rows,
                   "note": "a trial replaces the defaults when its ΔMED interval lies below zero on some kind "
                           "and above zero on none (the same rule for every method)"},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data-root", default="../shared/interaction")
    ap.add_argument("--kinds", default="NID,ID")
    ap.add_argument("--methods", default=",".join(TRIALS))
    ap.add_argument("--cv", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--json-dir", type=Path, default=None)
    args = ap.parse_args()
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [k for k in kinds if k not in SCENARIOS] + [m for m in methods if m not in TRIALS]
    if bad or not kinds or not methods:
        raise SystemExit(f"bench_tuning: unknown kind or method {bad}; kinds {list(SCENARIOS)}, methods {list(TRIALS)}")
    from irl.results import start_run, write_result
    run = start_run(CODE)
    jobs = jobs_of(args.data_root, kinds, methods, args.cv, args.seed, args.workers)
    fits = run_all(jobs, args.workers or multiprocessing.cpu_count())
    result = tables(summarise(fits), methods, kinds, args.cv)
    for tab in result.values():
        print("\n| " + " | ".join(tab["columns"]) + " |\n|" + "---|" * len(tab["columns"]))
        print("\n".join("| " + " | ".join(r) + " |" for r in tab["rows"]))
    if args.json_dir:
        print("wrote", write_result("tuning", result, run=run, seeds=[args.seed], out_dir=args.json_dir,
                                    data={"root": Path(args.data_root).name, "split": "train (cross-validated)",
                                          "scenarios": {k: SCENARIOS[k] for k in kinds}}))


if __name__ == "__main__":
    main()
