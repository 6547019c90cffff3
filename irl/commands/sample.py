"""``smirl sample``: run the SMIRL sampler on a split and print its quality figures.

Coverage (the closest sample to each demonstration, as the paper's MED ||P_gt - P||_F / N and as
ADE in metres), feasibility (checked independently of the sampler: Savitzky-Golay kinematics of
the sample positions against the limits, shapely rectangles against every recorded agent),
diversity (the spread of each feature over a demonstration's samples and whether the
demonstration's own features lie inside it: SMIRL needs samples on both sides), re-distribution
(distinct samples kept) and throughput. ``--plot`` draws one demonstration: its paths on the map,
the speed profiles with the suggestions by decision, and the feature histograms before and after
re-distribution.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from roundabout_env.errors import DataError

from irl.commands import add_common, add_config_options, add_executor, config_overrides, executor_config, one_scenario
from irl.sampler.feasibility import feasibility_figures



def register(sub) -> None:
    p = sub.add_parser("sample", help="sample alternatives for a split's demonstrations and report their quality")
    add_common(p)
    p.add_argument("--kind", choices=("NID", "ID"), default=None, help="demonstration kind (default: NID, ID on FT)")
    p.add_argument("--split", choices=("train", "fit", "val", "test", "reserve", "all"), default="train",
                   help="train (the paper's), fit/val (its validation carve-out), test, reserve or all")
    p.add_argument("--samples", type=int, default=500, help="samples per demonstration after re-distribution")
    p.add_argument("--bins", type=int, default=None, help="re-distribution bins per feature (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limit", type=int, default=None, help="only the first N demonstrations of the split")
    p.add_argument("--demo", default=None, metavar="KEY", help="only this demonstration (key or its tail, e.g. 003/91)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: the CPU count)")
    add_executor(p)
    p.add_argument("--cache", action="store_true", help="read/write the sample cache (throughput is then not measured)")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE.png", help="figures for one demonstration")
    add_config_options(p)
    p.set_defaults(func=run)


def run(args) -> dict:
    from irl.data.demonstrations import load_demonstrations
    from irl.learning.redistribution import DEFAULT_BINS, redistribute_sets
    from irl.learning.sample_features import check_memory, default_names, set_features
    from irl.sampler import sample_split
    from roundabout_env.scenario import load_scenario

    if args.samples < 1:
        raise ValueError(f"--samples must be positive, got {args.samples}")
    if args.limit is not None and args.limit < 1:
        raise ValueError(f"--limit must be positive, got {args.limit}")
    bins = DEFAULT_BINS if args.bins is None else args.bins
    if bins < 1:
        raise ValueError(f"--bins must be positive, got {bins}")
    ds, name = one_scenario(args)
    kind = args.kind or ("ID" if "FT" in name else "NID")
    sc = load_scenario(ds, name, progress=not args.quiet)
    dset = load_demonstrations(sc, name, kind, progress=False)
    demos = dset.split(args.split)
    if args.demo:
        demos = [d for d in dset.demos if d.key == args.demo or d.key.endswith("/" + args.demo)]
        if not demos:
            raise DataError(ds.root, f"no {kind} demonstration {args.demo!r} in {name}")
    if args.limit:
        demos = demos[:args.limit]
    if not demos:
        raise DataError(ds.root, f"no {kind} demonstrations in split {args.split!r} of {name}")
    try:
        check_memory(demos, args.samples, len(default_names(demos)))
    except ValueError as e:
        raise ValueError(f"--samples {args.samples}: {e}") from None

    cfg = config_overrides(args)["sampler"]
    t0 = time.perf_counter()
    sets = sample_split(demos, cfg, seed=args.seed, cache=args.cache, progress=not args.quiet,
                        executor=executor_config(args))
    wall = time.perf_counter() - t0
    empty = [d.key for d in demos if len(sets[d.key]) == 0]
    if empty:
        raise DataError(ds.root, f"the sampler found no feasible sample for {', '.join(empty)}")
    feats = set_features(demos, sets)
    idx = redistribute_sets(demos, feats, n_out=args.samples, bins=bins, seed=args.seed)

    out = {"data_root": str(ds.root), "scenario": name, "kind": kind, "split": args.split, "demos": len(demos),
           "seed": args.seed, "config_hash": cfg.hash, "bins": bins, "n_out": args.samples}
    K = np.array([len(sets[d.key]) for d in demos])
    out["samples_per_demo"] = _dist(K)
    out["coverage"] = coverage_figures(demos, sets)
    out["feasibility"] = feasibility_figures(demos, sets, cfg)
    out["diversity"] = diversity_figures(demos, feats)
    out["redistribution"] = {"distinct_of_n_out": _dist([len(np.unique(idx[d.key])) for d in demos])}
    out["throughput"] = {"wall_s": wall, "trajectories": int(K.sum()),
                         "trajectories_per_s": float(K.sum() / wall) if not args.cache else None,
                         "s_per_demo": wall / len(demos), "cached": bool(args.cache)}
    _print(out)
    if args.plot:
        d = demos[0]
        plot_demo(args.plot, sc.map, d, sets[d.key], feats[d.key], idx[d.key], bins)
        print(f"wrote {args.plot}")
        out["plot"] = {"output": str(args.plot), "demo": d.key}
    return out


# --- figures -------------------------------------------------------------------------------------

def _dist(x) -> dict:
    x = np.asarray(x, float)
    return {"mean": float(x.mean()), "median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "min": float(x.min()), "max": float(x.max())}


def closest_sample(demo, ss) -> tuple[int, float, float]:
    """Index of the sample closest to the demonstration (by MED), its MED and its ADE (m)."""
    d = ss.xy - demo.xy[None]
    med = np.sqrt((d ** 2).sum((1, 2))) / demo.n
    i = int(med.argmin())
    return i, float(med[i]), float(np.hypot(d[i, :, 0], d[i, :, 1]).mean())


def coverage_figures(demos, sets) -> dict:
    best = [closest_sample(d, sets[d.key]) for d in demos]
    med, ade = np.array([b[1] for b in best]), np.array([b[2] for b in best])
    worst = np.argsort(-med)[:3]
    return {"med": _dist(med), "ade_m": _dist(ade),
            "worst": [{"demo": demos[i].key, "med": float(med[i]), "ade_m": float(ade[i])} for i in worst]}


def diversity_figures(demos, feats) -> dict:
    from roundabout_env.features import ID_FEATURES, NID_FEATURES, FeatureContext, feature_array
    names = ID_FEATURES if demos[0].kind == "ID" else NID_FEATURES
    demo_f = np.stack([feature_array(d.xy, FeatureContext.of(d), names) for d in demos])     # (D, F)
    lo = np.stack([feats[d.key].min(0) for d in demos])
    hi = np.stack([feats[d.key].max(0) for d in demos])
    inside = (lo <= demo_f) & (demo_f <= hi)
    # the spread of the samples relative to the spread of the demonstrations (one scale per feature)
    scale = np.where(demo_f.std(0) > 0, demo_f.std(0), 1.0)
    sd = np.stack([feats[d.key].std(0) for d in demos]) / scale
    return {"features": list(names),
            "share_inside_all": float(inside.all(1).mean()),
            "share_inside": {n: float(inside[:, k].mean()) for k, n in enumerate(names)},
            "sample_std_over_demo_std_median": {n: float(np.median(sd[:, k])) for k, n in enumerate(names)},
            "sample_range_median": {n: float(np.median(hi[:, k] - lo[:, k])) for k, n in enumerate(names)},
            "demo_feature_mean": {n: float(demo_f[:, k].mean()) for k, n in enumerate(names)}}


def _print(o: dict) -> None:
    c, f, dv, t = o["coverage"], o["feasibility"], o["diversity"], o["throughput"]
    fmt = lambda d, p=3: f"mean {d['mean']:.{p}f} median {d['median']:.{p}f} p90 {d['p90']:.{p}f} max {d['max']:.{p}f}"
    print(f"{o['scenario']} {o['kind']} {o['split']}: {o['demos']} demonstrations, samples per demo "
          f"min {o['samples_per_demo']['min']:.0f} median {o['samples_per_demo']['median']:.0f} "
          f"max {o['samples_per_demo']['max']:.0f}")
    print(f"  coverage, closest sample: MED {fmt(c['med'])}; ADE {fmt(c['ade_m'], 2)} m")
    print("    worst: " + ", ".join(f"{w['demo']} {w['med']:.3f}" for w in c["worst"]))
    print(f"  feasibility (independent check, {f['samples']} samples): start {100 * f['share_start']:.2f} %, "
          f"limits {100 * f['share_limits']:.2f} %, collision-free {100 * f['share_collision_free']:.2f} %, "
          f"all {100 * f['share_all']:.2f} %")
    print(f"  diversity: demonstration inside its samples' range, all features {100 * dv['share_inside_all']:.0f} %; "
          + ", ".join(f"{n} {100 * v:.0f} %" for n, v in dv["share_inside"].items()))
    print("    sample std / demonstrations' std (median): "
          + ", ".join(f"{n} {v:.2f}" for n, v in dv["sample_std_over_demo_std_median"].items()))
    r = o["redistribution"]["distinct_of_n_out"]
    print(f"  re-distribution to {o['n_out']} ({o['bins']} bins per feature): distinct samples "
          f"min {r['min']:.0f} median {r['median']:.0f} max {r['max']:.0f}")
    rate = f"{t['trajectories_per_s']:,.0f} trajectories/s, " if t["trajectories_per_s"] else "(from the cache) "
    print(f"  throughput: {t['trajectories']} trajectories in {t['wall_s']:.1f} s, {rate}{t['s_per_demo']:.2f} s/demo")


# --- plot ----------------------------------------------------------------------------------------

DECISION_COLORS = {"free": "tab:blue", "yield": "tab:orange", "pass": "tab:green"}


def plot_demo(path: Path, roadmap, demo, ss, feats: np.ndarray, idx: np.ndarray, bins: int) -> None:
    """Fig. 1 and 2 of the paper for one demonstration: paths on the map, speed profiles, feature histograms."""
    from roundabout_env.features import ID_FEATURES, NID_FEATURES, FeatureContext, feature_array
    from roundabout_env.kinematics import DT
    from roundabout_env.plotting import draw_map, figure, save_figure, zoom_to

    names = ID_FEATURES if demo.kind == "ID" else NID_FEATURES
    F = len(names)
    fig, _ = figure(figsize=(15, 12))
    fig.clf()
    gs = fig.add_gridspec(3, F, height_ratios=[1.1, 1.3, 1])
    ax_map = fig.add_subplot(gs[0, :])
    ax_v = fig.add_subplot(gs[1, :])
    rng = np.random.default_rng(0)
    show = rng.choice(len(ss), min(len(ss), 300), replace=False)
    draw_map(ax_map, roadmap, labels=False)
    for p in ss.paths_xy:
        ax_map.plot(*p.T, color="tab:blue", lw=0.6, alpha=0.6, zorder=2)
    for k in show:
        ax_map.plot(*ss.xy[k].T, color=DECISION_COLORS.get(str(ss.decision[k]), "0.5"), lw=0.4, alpha=0.25, zorder=2)
    ax_map.plot(*demo.xy.T, color="k", lw=2, zorder=4, label="demonstration")
    best, med, ade = closest_sample(demo, ss)
    ax_map.plot(*ss.xy[best].T, color="tab:red", lw=1.5, ls="--", zorder=5, label=f"closest sample (MED {med:.3f})")
    if demo.interaction is not None:
        it = demo.interaction
        ax_map.plot(*it.other_xy.T, color="tab:purple", lw=2, zorder=4, label="other vehicle")
        ax_map.scatter(*it.conflict_xy, s=80, marker="x", color="tab:purple", zorder=6, label="conflict point")
    ax_map.plot([], [], color="tab:blue", lw=0.6, label=f"smoothed paths ({len(ss.paths_xy)})")
    zoom_to(ax_map, np.r_[demo.xy, ss.xy[show].reshape(-1, 2)], margin=5.0)
    ax_map.legend(loc="best", fontsize=8)
    ax_map.set_title(f"{demo.key}: paths and {len(ss)} samples ({len(show)} shown)")

    t = np.arange(demo.n) * DT
    for k in show:
        ax_v.plot(t, ss.speed[k], color="0.6", lw=0.4, alpha=0.3)
    for dec, col in DECISION_COLORS.items():
        sel = np.nonzero(ss.suggested_decision == dec)[0]
        if len(sel):   # a few of the (many) suggestions, for legibility
            few = rng.choice(sel, min(len(sel), 25), replace=False)
            ax_v.plot(t, ss.suggested_speed[few].T, color=col, lw=1.0, alpha=0.9)
            ax_v.plot([], [], color=col, lw=1.0, label=f"suggested, {dec} ({len(few)} of {len(sel)})")
    ax_v.plot(t, demo.kin.speed, color="k", lw=2.5, label="demonstration")
    ax_v.plot(t, ss.speed[best], color="tab:red", lw=1.5, ls="--", label="closest sample")
    ax_v.set_xlabel("t [s]")
    ax_v.set_ylabel("speed [m/s]")
    ax_v.set_ylim(bottom=0)
    ax_v.legend(loc="best", fontsize=8)
    ax_v.plot([], [], color="0.6", lw=0.4, label=f"local samples ({len(show)} shown)")
    ax_v.set_title("speed profiles: suggested (time-optimal, coloured by decision) and local samples (grey)")

    f_demo = feature_array(demo.xy, FeatureContext.of(demo), names)
    for k, n in enumerate(names):
        ax = fig.add_subplot(gs[2, k])
        edges = np.linspace(feats[:, k].min(), feats[:, k].max(), 4 * bins + 1)
        ax.hist(feats[:, k], edges, color="0.6", alpha=0.8, density=True, label=f"sampled ({len(feats)})")
        ax.hist(feats[idx, k], edges, histtype="step", color="tab:red", lw=1.5, density=True,
                label=f"re-distributed ({len(idx)}, {len(np.unique(idx))} distinct)")
        ax.axvline(f_demo[k], color="k", lw=2, label="demonstration")
        ax.set_title(f"f_{n}", fontsize=9)
        ax.set_yticks([])
        if k == 0:
            ax.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=100, tight=True)
