"""Ablations of SMIRL's sample sets on the TRAINING split only (the test split is never read).

k-fold cross-validation (``--cv 5``, the default): the sets are sampled once per variant, each fold is fitted on
the other k-1 and scores its own held-out demonstrations, so every training demonstration counts; ``--cv 0``
fits on the project's "fit" split and scores its "val" split. Rows: both protocols (goal-conditioned "station",
the paper's, and free-end), the goal's station and final-speed bands and how offsets are drawn from them (and
ID's own station band), racing lines, knot perturbations, the number of local samples, yield / pass options, the
four re-distribution modes with their grids and sizes, and SMIRL's own options. Prints a Markdown table per
kind (NID on SR, ID on FT): held-out MED (m, mean ± standard error over the
demonstrations) of the argmax, its paired difference to the first row, the closest sample's MED, ADE / FDE of
the argmax, log-likelihood per demonstration, where the humans sit in their samples' a_lon / j_lon (median
percentile, after re-distribution), feasible samples per demonstration, distinct samples kept and, with
``--known-reward SEEDS``, the row's known-reward recovery on the synthetic sets (cosine min / mean, as
bench_known_reward.py, and the rms angle error its Fisher information predicts); then the worst held-out
demonstrations of the first row.

    PYTHONPATH=$PWD python benchmarks/bench_ablations.py --data-root ../shared/interaction [--kinds NID,ID]
        [--rows "default,free end"] [--cv 5] [--known-reward 10] [--workers 2] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from tqdm import tqdm

from bench_known_reward import known_reward
from irl.data.demonstrations import load_demonstrations
from irl.evaluation.metrics import evaluate
from irl.learning.sample_features import RedistributionConfig, default_names, sample_features
from irl.learning.smirl import SMIRL, SMIRLConfig
from irl.learning.trainer import TrainingData
from irl.sampler import SamplerConfig, sample_split
from roundabout_env.configs import merge_config
from roundabout_env.scenario import load_scenario

SCENARIOS = {"NID": "DR_USA_Roundabout_SR", "ID": "DR_USA_Roundabout_FT"}
# The goal rows name every goal field (tolerance, band, end speed), so that they do not depend on the defaults; a
# row's goal_tolerance holds for ID too (main() sets interaction_goal_tolerance None unless the row names it)
GOAL_25 = {"goal_tolerance": 2.5, "goal_band": "uniform", "goal_speed_tolerance": None}   # the goal defaults before
# name: (sampler overrides, re-distribution mode or RedistributionConfig fields[, SMIRL options]); the first row is
# the default configuration
ROWS = {
    "default": ({}, "bins"),
    "previous goal (2.5 m uniform + end speed free; the current racing lines)": (GOAL_25, "bins"),
    "tolerance 1 m": ({**GOAL_25, "goal_tolerance": 1.0}, "bins"),
    "tolerance 1 m edges": ({**GOAL_25, "goal_tolerance": 1.0, "goal_band": "edges"}, "bins"),
    "tolerance 1.5 m": ({**GOAL_25, "goal_tolerance": 1.5}, "bins"),
    "tolerance 1.5 m edges": ({**GOAL_25, "goal_tolerance": 1.5, "goal_band": "edges"}, "bins"),
    "tolerance 2 m": ({**GOAL_25, "goal_tolerance": 2.0}, "bins"),
    "tolerance 5 m": ({**GOAL_25, "goal_tolerance": 5.0}, "bins"),
    "tolerance 10 m": ({**GOAL_25, "goal_tolerance": 10.0}, "bins"),
    "end speed +-0.5 m/s": ({**GOAL_25, "goal_speed_tolerance": 0.5}, "bins"),
    "end speed +-1 m/s": ({**GOAL_25, "goal_speed_tolerance": 1.0}, "bins"),
    "end speed +-2 m/s": ({**GOAL_25, "goal_speed_tolerance": 2.0}, "bins"),
    "end speed +-0.5 m/s edges": ({**GOAL_25, "goal_speed_tolerance": 0.5, "goal_band": "edges"}, "bins"),
    "end speed +-1 m/s edges": ({**GOAL_25, "goal_speed_tolerance": 1.0, "goal_band": "edges"}, "bins"),
    "tolerance 1 m + end speed +-0.5 m/s": ({**GOAL_25, "goal_tolerance": 1.0, "goal_speed_tolerance": 0.5}, "bins"),
    "tolerance 1 m + end speed +-0.5 m/s edges": ({"goal_tolerance": 1.0, "goal_speed_tolerance": 0.5,
                                                   "goal_band": "edges"}, "bins"),
    "tolerance 1 m + end speed +-1 m/s edges": ({"goal_tolerance": 1.0, "goal_speed_tolerance": 1.0,
                                                 "goal_band": "edges"}, "bins"),
    "no racing lines": ({"paths": {"racing_fractions": []}}, "bins"),
    "one 0.25 racing line (previous default)": ({"paths": {"racing_fractions": [0.25]}}, "bins"),
    "one 0.25 racing line + re-distribution density": ({"paths": {"racing_fractions": [0.25]}}, "density"),
    "one 0.25 racing line + re-distribution random": ({"paths": {"racing_fractions": [0.25]}}, "random"),
    "one 0.25 racing line + re-distribution none": ({"paths": {"racing_fractions": [0.25]}}, "none"),
    "full racing lines": ({"paths": {"racing_fractions": [0.25, 1.0]}}, "bins"),   # the default since CV chose it
    "racing lines 0.25/0.5/1": ({"paths": {"racing_fractions": [0.25, 0.5, 1.0]}}, "bins"),
    "racing lines 0.5/1": ({"paths": {"racing_fractions": [0.5, 1.0]}}, "bins"),
    "racing lines 0.25/0.5": ({"paths": {"racing_fractions": [0.25, 0.5]}}, "bins"),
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
    # ID accuracy (issue 10): a tighter goal, re-distribution grids and sizes, l1, knot accelerations, yield / pass
    "tolerance 0.5 m edges": ({"goal_tolerance": 0.5}, "bins"),
    "tolerance 0.75 m edges": ({"goal_tolerance": 0.75}, "bins"),
    "tolerance 0.5 m uniform": ({"goal_tolerance": 0.5, "goal_band": "uniform"}, "bins"),
    "tolerance 0.5 m edges + end speed +-0.5 m/s": ({"goal_tolerance": 0.5, "goal_speed_tolerance": 0.5}, "bins"),
    "tolerance 0.25 m edges": ({"goal_tolerance": 0.25}, "bins"),
    "tolerance 0.25 m edges + end speed +-0.5 m/s": ({"goal_tolerance": 0.25, "goal_speed_tolerance": 0.5}, "bins"),
    "end speed +-0.5 m/s (edges; tolerance 1 m)": ({"goal_tolerance": 1.0, "goal_speed_tolerance": 0.5}, "bins"),
    "ID goal +-1 m (the previous default)": ({"interaction_goal_tolerance": None}, "bins"),
    "ID goal +-0.25 m": ({"interaction_goal_tolerance": 0.25}, "bins"),
    "bins 2": ({}, {"mode": "bins", "bins": 2}),
    "bins 4": ({}, {"mode": "bins", "bins": 4}),
    "bins 3 on a_lon / j_lon / v_des only": ({}, {"mode": "bins", "bins": (3, 3, 1, 3, 1, 1)}),
    "bins 3 on a_lat and the interaction features only": ({}, {"mode": "bins", "bins": (1, 1, 3, 1, 3, 3)}),
    "re-distribute to 250": ({}, {"mode": "bins", "n_samples": 250}),
    "re-distribute to 1000": ({}, {"mode": "bins", "n_samples": 1000}),
    "l1 0.1": ({}, "bins", {"l1": 0.1}),
    "knot acceleration 1.2": ({"speed": {"da_knot": 1.2}}, "bins"),
    "knot acceleration 1.6": ({"speed": {"da_knot": 1.6}}, "bins"),
    "stop decelerations 0.5/0.7/1.2/2/3": ({"interaction": {"stop_decels": [0.5, 0.7, 1.2, 2.0, 3.0]}}, "bins"),
    "yield gap 0 s": ({"interaction": {"yield_gap": 0.0}}, "bins"),
    "yield gap 1 s": ({"interaction": {"yield_gap": 1.0}}, "bins"),
    "pass gap 1 s": ({"interaction": {"pass_gap": 1.0}}, "bins"),
    "free end": ({"goal": "free"}, "bins"),
    "free end + density": ({"goal": "free"}, "density"),
    "free end + random": ({"goal": "free"}, "random"),
}
assert not [name for name in ROWS if "," in name]   # --rows splits on commas


def percentile_of_demo(sf, feature: str) -> np.ndarray:
    """(M,) percentage of each demonstration's samples below it in ``feature``."""
    j = sf.names.index(feature)
    below = np.where(sf.mask, sf.f_samples[..., j] < sf.f_demo[:, None, j], False).sum(1)
    return 100.0 * below / np.maximum(sf.mask.sum(1), 1)


def cv_folds(train: list, k: int, seed: int = 0) -> list[tuple[list, list]]:
    """k seeded folds of the training split as (fit, held-out) pairs: every training demonstration is held
    out exactly once (k-fold cross-validation; the folds depend on ``seed`` and the demonstrations' order)."""
    if not 2 <= k <= len(train):
        raise SystemExit(f"--cv must be between 2 and the {len(train)} training demonstrations, got {k}")
    fold = np.empty(len(train), int)
    fold[np.random.default_rng([seed, 2]).permutation(len(train))] = np.arange(len(train)) % k
    return [([d for d, f in zip(train, fold) if f != i], [d for d, f in zip(train, fold) if f == i])
            for i in range(k)]


def redistribution_config(mode: str | dict, seed: int) -> RedistributionConfig:
    """A row's re-distribution: a mode name, or RedistributionConfig fields (e.g. {"mode": "bins", "bins": 2})."""
    return RedistributionConfig(**({"mode": mode} if isinstance(mode, str) else mode), seed=seed)


def validation_row(train: list, folds: list[tuple[list, list]], sampler: SamplerConfig, mode: str | dict,
                   seed: int = 0, workers: int | None = None, smirl: dict | None = None) -> dict:
    """Sample ``train`` once with one sampler config, then for each (fit, held-out) fold fit SMIRL (options
    ``smirl``, re-distribution ``mode``) on fit and score it on held-out; per-demonstration figures of all folds."""
    names = default_names(train)
    rc = redistribution_config(mode, seed)
    t0 = time.perf_counter()
    sets = sample_split(train, sampler, seed=seed, workers=workers, progress=False)
    t_sample = time.perf_counter() - t0
    per = {k: [] for k in ("key", "med", "closest", "ade", "fde", "loglik", "pct_a_lon", "pct_j_lon", "distinct",
                           "n_samples", "goal")}
    for fit, held in folds:
        reward, history = SMIRL(merge_config(SMIRLConfig(), smirl or {}, "smirl")).fit(
            TrainingData.of(fit, sets, names, rc, seed=seed))
        sf = sample_features(held, sets, names, rc)
        ev = evaluate(reward, sf.f_demo, sf.f_samples, sf.mask, sf.xy_demo, sf.xy_samples, method="SMIRL")
        per["key"] += sf.keys
        per["med"] += ev.med.tolist()
        per["closest"] += [float(np.sqrt(((x - xd[None]) ** 2).sum((1, 2))).min() / len(xd))   # the paper's MED
                           for x, xd in zip(sf.xy_samples, sf.xy_demo)]
        per["ade"] += ev.ade.tolist()
        per["fde"] += ev.fde.tolist()
        per["loglik"] += np.asarray(ev.log_likelihood, float).tolist()
        per["pct_a_lon"] += percentile_of_demo(sf, "a_lon").tolist()
        per["pct_j_lon"] += percentile_of_demo(sf, "j_lon").tolist()
        per["distinct"] += [len(np.unique(sf.f_samples[i][sf.mask[i]], axis=0)) for i in range(len(held))]
        per["n_samples"] += [len(sets[d.key]) for d in held]
        per["goal"] += [sets[d.key].stats.get("goal", sampler.goal) for d in held]
    mean_se = lambda x: (float(np.mean(x)), float(np.std(x, ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0)
    return {"med": mean_se(per["med"]), "med_closest": mean_se(per["closest"]), "loglik": mean_se(per["loglik"]),
            "ade": float(np.mean(per["ade"])), "fde": float(np.mean(per["fde"])), "per_demo": per,
            "pct_a_lon": float(np.median(per["pct_a_lon"])), "pct_j_lon": float(np.median(per["pct_j_lon"])),
            "samples": float(np.median(per["n_samples"])), "distinct": float(np.median(per["distinct"])),
            "sampling_s": t_sample, "n_scored": len(per["med"])}


def known_reward_column(kind: str, sampler: SamplerConfig, mode: str | dict, seeds: int, seed: int,
                        workers: int | None, smirl: dict | None) -> dict:
    """The row's known-reward recovery on the synthetic sets (its sampler, re-distribution and SMIRL options
    on top of the recovery's l1 = 0): cosine min / mean over ``seeds``."""
    cfg = merge_config(SMIRLConfig(l1=0.0), smirl or {}, "smirl")
    r = known_reward(kind, seeds, sampler=sampler, redistribution=redistribution_config(mode, seed),
                     smirl=cfg, workers=workers)
    return {"cos_min": float(r["cosine"].min()), "cos_mean": float(r["cosine"].mean()),
            "cosines": r["cosine"].tolist(), "fisher_angle": r["fisher"]["angle_rms"]}


def table(kind: str, rows: dict[str, dict], protocol: str) -> str:
    first = next(iter(rows.values()))
    pm = lambda x, d=3: f"{x[0]:.{d}f} ± {x[1]:.{d}f}"
    kr = lambda r: f"{r['cos_min']:.3f} / {r['cos_mean']:.3f} ({r['fisher_angle']:.3f})" if "cos_min" in r else ""
    base = np.asarray(first["per_demo"]["med"])

    def paired(r: dict) -> str:   # the same demonstrations in every row: the paired difference is far less noisy
        d = np.asarray(r["per_demo"]["med"]) - base
        return f"{d.mean():+.3f} ± {d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else 0.0:.3f}"

    head = (f"{kind}: {protocol}, {first['n_scored']} demonstrations scored (mean ± standard error over them; "
            f"ΔMED: paired difference to the first row)\n\n"
            "| variant | MED (m) | ΔMED (m) | closest (m) | ADE / FDE (m) | log-lik / demo | a_lon pct | j_lon pct | samples "
            "| distinct | known-reward cosine min / mean (Fisher-predicted angle error, rad) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [f"| {name} | {pm(r['med'])} | {paired(r)} | {pm(r['med_closest'])} | {r['ade']:.2f} / {r['fde']:.2f} | "
             f"{pm(r['loglik'], 2)} | {r['pct_a_lon']:.0f} | {r['pct_j_lon']:.0f} | {r['samples']:.0f} | "
             f"{r['distinct']:.0f} | {kr(r)} |" for name, r in rows.items()]
    return "\n".join(["", head, *lines])


def worst(kind: str, name: str, r: dict, count: int = 5) -> str:
    """The demonstrations of row ``name`` with the largest MED, beside their closest sample's MED: a high
    closest MED means the sample set misses the human, a low one that the reward picks the wrong sample."""
    d = r["per_demo"]
    order = np.argsort(d["med"])[::-1][:count]
    lines = [f"| {d['key'][i]} | {d['med'][i]:.3f} | {d['closest'][i]:.3f} | {d['ade'][i]:.2f} | "
             f"{d['fde'][i]:.2f} | {d['n_samples'][i]} | {d['goal'][i]} |" for i in order]
    share = float(np.mean(np.asarray(d["med"]) - np.asarray(d["closest"])))
    return "\n".join([f"\n{kind}, {name}: the {count} worst held-out demonstrations (mean MED above the closest "
                      f"sample's: {share:.3f} m)\n", "| demonstration | MED | closest | ADE | FDE | samples | goal |",
                      "|---|---|---|---|---|---|---|", *lines])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-root", default="../shared/interaction")
    ap.add_argument("--kinds", default="NID,ID")
    ap.add_argument("--rows", default=None, help=f"comma-separated rows (default all: {', '.join(ROWS)})")
    ap.add_argument("--cv", type=int, default=5, help="k-fold cross-validation over the training split "
                    "(0: fit on the project's fit split, score its val split)")
    ap.add_argument("--known-reward", type=int, default=0, metavar="SEEDS",
                    help="also each row's known-reward recovery on the synthetic sets over this many seeds")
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
        if args.cv:
            train = dset.split("train")
            folds, protocol = cv_folds(train, args.cv, args.seed), f"{args.cv}-fold cross-validation over training"
        else:
            train = dset.split("fit") + dset.split("val")
            folds, protocol = [(dset.split("fit"), dset.split("val"))], "fit -> val"
        out[kind] = {}
        for name in tqdm(names, desc=f"{kind} variants", unit="row"):
            overrides, mode, *smirl = ROWS[name]
            if "goal_tolerance" in overrides:   # a row's station band is that of both kinds unless it names ID's
                overrides = {"interaction_goal_tolerance": None, **overrides}
            sampler = SamplerConfig().replace(**overrides)
            try:
                r = validation_row(train, folds, sampler, mode, args.seed, args.workers, smirl[0] if smirl else None)
            except ValueError as exc:   # e.g. a variant that leaves a demonstration without a feasible sample
                tqdm.write(f"[{kind}] {name}: left out of the table: {exc}")
                continue
            if args.known_reward:
                r.update(known_reward_column(kind, sampler, mode, args.known_reward, args.seed, args.workers,
                                             smirl[0] if smirl else None))
            out[kind][name] = r
            tqdm.write(f"[{kind}] {name}: MED {r['med'][0]:.3f} ± {r['med'][1]:.3f} m, log-lik {r['loglik'][0]:.2f}, "
                       f"distinct {r['distinct']:.0f} ({r['sampling_s']:.0f} s sampling)"
                       + (f", known-reward cosine {r['cos_min']:.3f} / {r['cos_mean']:.3f}, Fisher-predicted angle "
                          f"error {r['fisher_angle']:.3f} rad" if "cos_min" in r else ""))
        print(table(kind, out[kind], protocol), flush=True)
        print(worst(kind, names[0], out[kind][names[0]]), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
