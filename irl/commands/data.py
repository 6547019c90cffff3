"""``smirl data summary`` and ``smirl data plot``."""
from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import numpy as np

from irl.commands import add_common, dataset_and_scenarios, one_scenario


def register(sub) -> None:
    data = sub.add_parser("data", help="inspect a dataset: scenarios, tracks, demonstrations")
    dsub = data.add_subparsers(dest="action", required=True)
    s = dsub.add_parser("summary", help="scenarios, files, tracks, NID/ID counts, splits, feature statistics")
    add_common(s)
    s.set_defaults(func=summary)
    pl = dsub.add_parser("plot", help="the map with the selected demonstrations")
    add_common(pl)
    pl.add_argument("--kind", choices=("NID", "ID", "both"), default="both")
    pl.add_argument("-o", "--output", type=Path, required=True, help="PNG file to write")
    pl.set_defaults(func=plot)


def summary(args) -> dict:
    from irl.data.demonstrations import load_demonstrations, nid_routes
    from roundabout_env.features import ID_FEATURES, NID_FEATURES, FeatureContext, feature_array
    from roundabout_env.scenario import load_scenario

    ds, names = dataset_and_scenarios(args)
    out = {"data_root": str(ds.root), "scenarios": {}}
    for name in names:
        t0 = time.perf_counter()
        sc = load_scenario(ds, name, progress=not args.quiet)
        t_load = time.perf_counter() - t0
        m = sc.map
        entry = {
            "files": len(sc.files), "tracks": sc.n_tracks,
            "tracks_per_file": {f"{f.file.index:03d}": len(f.tracks) for f in sc.files},
            "agent_types": dict(Counter(t.agent_type for f in sc.files for t in f.tracks)),
            "pedestrian_files_skipped": len(ds.pedestrian_files(name)),
            "map": {"lanelets": len(m.lanelets), "ring_lanelets": len(m.ring), "ring_length_m": m.ring_length,
                    "ring_center": m.center.tolist(), "ring_radius_m": m.ring_radius,
                    "entries": sorted(m.entries), "exits": sorted(m.exits), "speed_limit_mps": m.speed_limit,
                    "merges": [g.arm for g in m.merges], "ring_lanes": m.ring_lanes,
                    "entry_lanes": {k: len(v) for k, v in m.arm_lanes(m.entries).items()},
                    "exit_lanes": {k: len(v) for k, v in m.arm_lanes(m.exits).items()},
                    "approaches": {"entries": m.arm_lanes(m.entries), "exits": m.arm_lanes(m.exits)}},
            "off_graph_tracks": sum(not mt.follows_graph for f in sc.files for mt in f.matches),
            "off_graph": _off_graph(sc),
            "parked_tracks": sum(mt.parked for f in sc.files for mt in f.matches),
            "load_seconds": t_load,
        }
        speeds = np.concatenate([t.kin.speed for f in sc.files for t in f.tracks])
        moving = speeds[speeds > 0.5]
        entry["speed_percentiles_moving"] = dict(zip(("p50", "p85", "p95", "p99"),
                                                     np.percentile(moving, [50, 85, 95, 99]).round(2).tolist()))
        for kind, feats in (("NID", NID_FEATURES), ("ID", ID_FEATURES)):
            t1 = time.perf_counter()
            dset = load_demonstrations(sc, name, kind, progress=False)
            demos = dset.demos
            info = {"count": len(demos),
                    "per_file": {f"{f.file.index:03d}": sum(d.file_index == f.file.index for d in demos)
                                 for f in sc.files},
                    "splits": dict(Counter(d.split for d in demos)),
                    "routes": {f"{a}->{b}": n for (a, b), n in Counter(d.route for d in demos).items()}}
            if demos:
                frames = np.array([d.n for d in demos])
                info["frames"] = {"min": int(frames.min()), "median": float(np.median(frames)), "max": int(frames.max())}
                F = np.stack([feature_array(d.xy, FeatureContext.of(d), feats) for d in demos])
                info["features_raw"] = {n: {"mean": float(F[:, k].mean()), "std": float(F[:, k].std())}
                                        for k, n in enumerate(feats)}
                if kind == "ID":
                    info["ego_first"] = int(sum(d.interaction.ego_first for d in demos))
                    info["ego_yields"] = len(demos) - info["ego_first"]
                    info["by_merge"] = dict(Counter(d.meta["merge"] for d in demos))
                    info["window_s"] = {"min": float(min(d.duration for d in demos)),
                                        "median": float(np.median([d.duration for d in demos])),
                                        "max": float(max(d.duration for d in demos))}
            if kind == "NID":
                choice, _ = nid_routes(sc)
                info["route_choice"] = {"rule": choice.rule, "routes": [f"{a}->{b}" for a, b in choice.routes],
                                        "candidates": list(choice.candidates)}
            info["seconds"] = time.perf_counter() - t1
            entry[kind] = info
        entry["seconds"] = time.perf_counter() - t0
        out["scenarios"][name] = entry
        _print_summary(name, entry)
    return out


def _off_graph(sc) -> dict:
    """The tracks that leave the routing graph, by reason, with the steps the map does not contain; and the
    tracks that follow it only through steps its geometry holds (by reason, with the steps)."""
    matches = [mt for f in sc.files for mt in f.matches]
    off = [mt for mt in matches if not mt.follows_graph]
    steps = Counter(f"{a}->{b}" for mt in off for a, b in mt.jumps)
    geometric = [mt for mt in matches if mt.follows_graph and mt.geometric]
    return {"tracks": len(off), "fraction": len(off) / max(len(matches), 1),
            "by_reason": dict(Counter(mt.off_graph_reason for mt in off)),
            "steps_not_in_map": dict(steps.most_common(20)),
            "geometric_tracks": len(geometric),
            "geometric_by_reason": dict(Counter(r for mt in geometric for r in sorted({r for _, _, r in mt.geometric}))),
            "geometric_steps": dict(Counter(f"{a}->{b} {r}" for mt in geometric for a, b, r in mt.geometric).most_common(20)),
            "lane_changing_tracks": sum(bool(mt.lane_changes) for mt in matches if mt.follows_graph),
            "lane_changes": sum(len(mt.lane_changes) for mt in matches if mt.follows_graph)}


def _print_summary(name: str, e: dict) -> None:
    m = e["map"]
    print(f"{name}: {e['files']} files, {e['tracks']} tracks ({', '.join(f'{k} {v}' for k, v in e['agent_types'].items())})")
    print(f"  map: {m['lanelets']} lanelets, ring {m['ring_lanelets']} lanelets {m['ring_length_m']:.1f} m "
          f"(radius {m['ring_radius_m']:.1f} m), entries {' '.join(m['entries'])}, exits {' '.join(m['exits'])}, "
          f"speed limit {m['speed_limit_mps']:.2f} m/s")
    print(f"  roundabout: {m['ring_lanes']}-lane ring; entries " + ", ".join(f"{k} {n} lane(s)" for k, n in m["entry_lanes"].items())
          + "; exits " + ", ".join(f"{k} {n} lane(s)" for k, n in m["exit_lanes"].items()))
    og = e["off_graph"]
    print(f"  map matching: {og['tracks']} tracks ({100 * og['fraction']:.1f} %) leave the routing graph ("
          + ", ".join(f"{k} {v}" for k, v in og["by_reason"].items()) + f"), {og['geometric_tracks']} follow it through "
          "steps only the map's geometry holds (" + ", ".join(f"{k} {v}" for k, v in og["geometric_by_reason"].items())
          + f"), {og['lane_changing_tracks']} change lanes "
          f"({og['lane_changes']} changes), {e['parked_tracks']} parked; "
          f"moving speeds p50/p85/p95/p99 " + "/".join(str(v) for v in e["speed_percentiles_moving"].values()) + " m/s")
    for kind in ("NID", "ID"):
        i = e[kind]
        line = f"  {kind}: {i['count']}"
        if i["count"]:
            line += f" (per file {', '.join(str(v) for v in i['per_file'].values())}); splits " + \
                    ", ".join(f"{k} {v}" for k, v in sorted(i["splits"].items()))
            if kind == "ID":
                line += f"; ego yields {i['ego_yields']}, goes first {i['ego_first']}; by merge " + \
                        ", ".join(f"{k} {v}" for k, v in i["by_merge"].items())
            print(line)
            print("     features (raw, mean +- std): " + ", ".join(
                f"{n} {v['mean']:.3g} +- {v['std']:.2g}" for n, v in i["features_raw"].items()))
        else:
            print(line)
        if kind == "NID":
            print("     " + _route_choice_line(i["route_choice"]))
    print(f"  time: {e['seconds']:.1f} s (loading and map matching {e['load_seconds']:.1f} s)")


def _route_choice_line(c: dict) -> str:
    """Which routes the NID rule took and why: the free drives and tracks of every road across."""
    why = "the road across with the most free drives" if c["rule"] == "main road" else "NIDRules.routes"
    roads = [f"{' / '.join(r['directions'])} {r['free_drives']} free of {r['tracks']} tracks ("
             + ", ".join(f"{k} {v}" for k, v in r["routes"].items() if v) + ")" for r in c["candidates"]]
    return (f"routes ({c['rule']}: {why}): {', '.join(c['routes']) or 'none'}; "
            f"roads across: {'; '.join(roads) or 'none'}")


def plot(args) -> dict:
    from irl.data.demonstrations import load_demonstrations
    from roundabout_env.plotting import draw_map, figure, save_figure
    from roundabout_env.scenario import load_scenario

    ds, name = one_scenario(args)
    sc = load_scenario(ds, name, progress=not args.quiet)
    kinds = ("NID", "ID") if args.kind == "both" else (args.kind,)
    fig, axes = figure(1, len(kinds), figsize=(7 * len(kinds), 7), squeeze=False)
    counts = {}
    colors = {"train": "tab:blue", "test": "tab:red", "reserve": "0.7"}
    for ax, kind in zip(axes[0], kinds):
        draw_map(ax, sc.map)
        demos = load_demonstrations(sc, sc.name, kind, progress=False).demos
        counts[kind] = len(demos)
        if kind == "NID":
            for split in ("reserve", "train", "test"):
                sel = [d for d in demos if d.split == split]
                for k, d in enumerate(sel):
                    ax.plot(*d.xy.T, color=colors[split], lw=0.8, alpha=0.6, label=f"{split} ({len(sel)})" if k == 0 else None)
        else:
            shown = [d for d in demos if d.split != "reserve"][:60]
            for k, d in enumerate(shown):
                ax.plot(*d.xy.T, color="tab:blue", lw=1.0, alpha=0.7, label="ego (merging)" if k == 0 else None)
                ax.plot(*d.interaction.other_xy.T, color="tab:red", lw=1.0, alpha=0.7, label="other (in the ring)" if k == 0 else None)
            pts = np.array([g.xy for g in sc.map.merges])
            if len(pts):
                ax.scatter(*pts.T, s=60, marker="o", facecolor="none", edgecolor="tab:orange", lw=2, zorder=5, label="merge points")
        ax.set_title(f"{sc.name}: {kind} ({len(demos)})")
        ax.legend(loc="upper right", fontsize=8)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, args.output, dpi=110, tight=True)
    print(f"wrote {args.output}")
    return {"output": str(args.output), "scenario": sc.name, "counts": counts}
