"""Ablations of SMIRL's sample sets on the VALIDATION split: fit on "fit", score on "val" (the test split is
never read). Rows: both protocols (goal-conditioned "station", the paper's, and free-end), the goal tolerance,
the final speed as a second goal condition, racing lines, knot perturbations, the number of local samples, the four
re-distribution modes and SMIRL's own options. Prints a Markdown table per kind (NID on SR, ID on FT): val MED (m)
of the argmax and of the closest sample, ADE / FDE of the argmax, log-likelihood per demonstration, where the
humans sit in their samples' a_lon / j_lon (median percentile, after re-distribution), feasible samples per
demonstration and distinct samples kept; then the worst val demonstrations of the first row.

    PYTHONPATH=$PWD python benchmarks/bench_ablations.py --data-root ../shared/interaction [--kinds NID,ID]
        [--rows "default,free end"] [--workers 2] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from irl.data.demonstrations import load_demonstrations
from irl.evaluation.metrics import evaluate
from irl.learning.sample_features import RedistributionConfig, default_names, sample_features
from irl.learning.smirl import SMIRL, SMIRLConfig
from irl.learning.trainer import TrainingData
from irl.sampler import SamplerConfig, sample_split
from roundabout_env.configs import merge_config
from roundabout_env.scenario import load_scenario

SCENARIOS = {"NID": "DR_USA_Roundabout_SR", "ID": "DR_USA_Roundabout_FT"}
# name: (sampler overrides, re-distribution mode[, SMIRL options]); the first row is the default configuration
ROWS = {
    "default": ({}, "bins"),
    "tolerance 1 m": ({"goal_tolerance": 1.0}, "bins"),
    "tolerance 5 m": ({"goal_tolerance": 5.0}, "bins"),
    "tolerance 10 m": ({"goal_tolerance": 10.0}, "bins"),
    "end speed free": ({"goal_speed_tolerance": None}, "bins"),
    "end speed +-0.5 m/s": ({"goal_speed_tolerance": 0.5}, "bins"),
    "end speed +-1 m/s": ({"goal_speed_tolerance": 1.0}, "bins"),
    "end speed +-2 m/s": ({"goal_speed_tolerance": 2.0}, "bins"),
    "no racing lines": ({"paths": {"racing_fractions": []}}, "bins"),
    "full racing lines": ({"paths": {"racing_fractions": [0.25, 1.0]}}, "bins"),
    "knot acceleration 0.4": ({"speed": {"da_knot": 0.4}}, "bins"),
    "n_local 6": ({"speed": {"n_local": 6}}, "bins"),
    "perturbation scales 0.25/0.5/1": ({"speed": {"perturbation_scales": [0.25, 0.5, 1.0]}}, "bins"),
    "perturbation scales 0.1/0.25/1": ({"speed": {"perturbation_scales": [0.1, 0.25, 1.0]}}, "bins"),
    "suggestion smoothing 0/1.5/3 s": ({"speed": {"suggestion_smoothing": [0.0, 1.5, 3.0]}}, "bins"),
    "re-distribution density": ({}, "density"),
    "re-distribution random": ({}, "random"),
    "re-distribution none": ({}, "none"),
    "l1 0": ({}, "bins", {"l1": 0.0}),
    "l1 0.01": ({}, "bins", {"l1": 1e-2}),
    "demo out of Z": ({}, "bins", {"include_demo_in_partition": False}),
    "free end": ({"goal": "free"}, "bins"),
    "free end + density": ({"goal": "free"}, "density"),
    "free end + random": ({"goal": "free"}, "random"),
}


def percentile_of_demo(sf, feature: str) -> float:
    """Median over demonstrations of the percentage of a demonstration's samples below it in ``feature``."""
    j = sf.names.index(feature)
    below = np.where(sf.mask, sf.f_samples[..., j] < sf.f_demo[:, None, j], False).sum(1)
    return float(np.median(100.0 * below / np.maximum(sf.mask.sum(1), 1)))


def validation_row(fit: list, val: list, sampler: SamplerConfig, mode: str, seed: int = 0,
                   workers: int | None = None, smirl: dict | None = None) -> dict:
    """Fit SMIRL (options ``smirl``) on ``fit`` and score it on ``val`` with one sampler config and
    re-distribution mode."""
    names = default_names(fit)
    rc = RedistributionConfig(mode=mode, seed=seed)
    t0 = time.perf_counter()
    sets = sample_split(fit + val, sampler, seed=seed, workers=workers, progress=False)
    t_sample = time.perf_counter() - t0
    reward, history = SMIRL(merge_config(SMIRLConfig(), smirl or {}, "smirl")).fit(
        TrainingData.of(fit, sets, names, rc, seed=seed))
    sf = sample_features(val, sets, names, rc)
    ev = evaluate(reward, sf.f_demo, sf.f_samples, sf.mask, sf.xy_demo, sf.xy_samples, method="SMIRL")
    distinct = [len(np.unique(sf.f_samples[i][sf.mask[i]], axis=0)) for i in range(len(val))]
    closest = [float(np.sqrt(((x - xd[None]) ** 2).sum((1, 2))).min() / len(xd))   # the paper's MED
               for x, xd in zip(sf.xy_samples, sf.xy_demo)]
    return {"med": float(np.mean(ev.med)), "med_closest": float(np.mean(closest)),
            "ade": float(np.mean(ev.ade)), "fde": float(np.mean(ev.fde)),
            "per_demo": {"key": sf.keys, "med": ev.med.tolist(), "closest": closest, "ade": ev.ade.tolist(),
                         "fde": ev.fde.tolist(), "n_samples": [len(sets[d.key]) for d in val],
                         "goal": [sets[d.key].stats.get("goal", sampler.goal) for d in val]},
            "loglik": float(np.mean(ev.log_likelihood)),
            "pct_a_lon": percentile_of_demo(sf, "a_lon"), "pct_j_lon": percentile_of_demo(sf, "j_lon"),
            "samples": float(np.median([len(sets[d.key]) for d in val])), "distinct": float(np.median(distinct)),
            "weights": reward.normalized_weights(), "sampling_s": t_sample}


def table(kind: str, rows: dict[str, dict]) -> str:
    first = next(iter(rows.values()))
    head = (f"{kind}: fit {first['n_fit']}, val {first['n_val']} demonstrations\n\n"
            "| variant | val MED (m) | closest (m) | ADE / FDE (m) | log-lik / demo | a_lon pct | j_lon pct | samples "
            "| distinct |\n|---|---|---|---|---|---|---|---|---|")
    lines = [f"| {name} | {r['med']:.3f} | {r['med_closest']:.3f} | {r['ade']:.2f} / {r['fde']:.2f} | "
             f"{r['loglik']:.2f} | {r['pct_a_lon']:.0f} | {r['pct_j_lon']:.0f} | {r['samples']:.0f} | "
             f"{r['distinct']:.0f} |" for name, r in rows.items()]
    return "\n".join(["", head, *lines])


def worst(kind: str, name: str, r: dict, count: int = 5) -> str:
    """The demonstrations of row ``name`` with the largest MED, beside their closest sample's MED: a high
    closest MED means the sample set misses the human, a low one that the reward picks the wrong sample."""
    d = r["per_demo"]
    order = np.argsort(d["med"])[::-1][:count]
    lines = [f"| {d['key'][i]} | {d['med'][i]:.3f} | {d['closest'][i]:.3f} | {d['ade'][i]:.2f} | "
             f"{d['fde'][i]:.2f} | {d['n_samples'][i]} | {d['goal'][i]} |" for i in order]
    share = float(np.mean(np.asarray(d["med"]) - np.asarray(d["closest"])))
    return "\n".join([f"\n{kind}, {name}: the {count} worst val demonstrations (mean MED above the closest "
                      f"sample's: {share:.3f} m)\n", "| demonstration | MED | closest | ADE | FDE | samples | goal |",
                      "|---|---|---|---|---|---|---|", *lines])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-root", default="../shared/interaction")
    ap.add_argument("--kinds", default="NID,ID")
    ap.add_argument("--rows", default=None, help=f"comma-separated rows (default all: {', '.join(ROWS)})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    names = [r.strip() for r in args.rows.split(",")] if args.rows else list(ROWS)
    unknown = [r for r in names if r not in ROWS]
    if unknown:
        raise SystemExit(f"unknown rows {unknown}; known: {', '.join(ROWS)}")
    out = {}
    for kind in (k.strip() for k in args.kinds.split(",")):
        sc = load_scenario(args.data_root, SCENARIOS[kind], progress=False)
        dset = load_demonstrations(sc, sc.name, kind, progress=False)
        fit, val = dset.split("fit"), dset.split("val")
        out[kind] = {}
        for name in names:
            overrides, mode, *smirl = ROWS[name]
            r = validation_row(fit, val, SamplerConfig().replace(**overrides), mode, args.seed, args.workers,
                               smirl[0] if smirl else None)
            out[kind][name] = {**r, "n_fit": len(fit), "n_val": len(val)}
            print(f"[{kind}] {name}: val MED {r['med']:.3f} m, log-lik {r['loglik']:.2f}, "
                  f"distinct {r['distinct']:.0f} ({r['sampling_s']:.0f} s sampling)", flush=True)
        print(table(kind, out[kind]), flush=True)
        print(worst(kind, names[0], out[kind][names[0]]), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
