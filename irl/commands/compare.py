"""``smirl compare`` (the paper's tables on a dataset root) and ``smirl demo`` (the same on the embedded data)."""
from __future__ import annotations

import importlib
import json
import time
from dataclasses import asdict, is_dataclass, replace
from functools import partial
from pathlib import Path
from typing import Mapping

from irl.evaluation.whole_dataset import MIN_TRAINING_DEMONSTRATIONS
from irl.model.reward import json_default
from roundabout_env.cache import write_text
from roundabout_env.errors import DataError

from irl.commands import (add_common, add_config_options, add_executor, config_overrides, dataset_and_scenarios,
                          executor_config, load_plugins)

REAL = {"NID": "DR_USA_Roundabout_SR", "ID": "DR_USA_Roundabout_FT"}


def register(sub) -> None:
    p = sub.add_parser("compare", help="reproduce the paper's tables (I-VII and time) on a dataset root")
    add_common(p, scenario=False)
    _options(p)
    add_executor(p)
    p.set_defaults(func=compare)
    d = sub.add_parser("demo", help="the whole pipeline on the embedded synthetic roundabouts (seconds)")
    d.add_argument("--json", type=Path, default=None, metavar="PATH")
    d.add_argument("--quiet", action="store_true")
    d.add_argument("--out", type=Path, default=Path("results/demo"), help="folder for tables, JSON and figures")
    d.add_argument("--seed", type=int, default=0)
    add_result_file_options(d)
    # the unseen roundabouts' test split: 23 of their 72 demonstrations; all 72 were half the demo's sampling
    # (26.9 of 54 CPU-s, 9.8 now; bench_pipeline --study demo). Its generalization table says so; "all" scores
    # on every one of them, as compare does
    _unseen_split(d, "test")
    # SMIRL alone by default: the baselines' fits (GCL trains a PPO policy) take minutes, not seconds
    d.add_argument("--methods", default="SMIRL", help=argparse_methods_help().replace("default: all", "default: SMIRL"))
    add_config_options(d, plugins=True)
    d.set_defaults(func=demo, data_root=None, kinds="NID,ID", seen_nid=None, seen_id=None, unseen=None,
                   protocols="station,free")


def _unseen_split(p, default: str) -> None:
    p.add_argument("--unseen-split", choices=("all", "test"), default=default,
                   help=f"score on all the demonstrations of each unseen roundabout, or its test split only "
                        f"(default {default})")


def _split_of(args) -> str:
    return getattr(args, "unseen_split", "all")


def argparse_methods_help() -> str:
    from irl.learning.trainer import available_methods
    return f"comma-separated methods (available: {', '.join(available_methods())}; default: all)"


def _options(p) -> None:
    p.add_argument("--kinds", default="NID,ID", help="NID, ID or both (default)")
    p.add_argument("--protocols", default="station,free",
                   help="sampler protocols, the paper's goal-conditioned 'station' and/or 'free' end (default both)")
    p.add_argument("--seen-nid", default=None, help="scenario for NID (default: SR, or the synthetic roundabout)")
    p.add_argument("--seen-id", default=None, help="scenario for ID (default: FT, or the synthetic roundabout)")
    p.add_argument("--unseen", default=None,
                   help="comma-separated unseen scenarios (default: every other roundabout of the root)")
    p.add_argument("--all-files", action="store_true",
                   help="the whole dataset: train each kind on every roundabout of the root that has "
                        "--min-demos demonstrations of it, each time with every other roundabout as unseen")
    p.add_argument("--min-demos", type=int, default=None, metavar="N",
                   help="with --all-files: demonstrations a roundabout needs to train a kind (default "
                        f"{MIN_TRAINING_DEMONSTRATIONS}; fewer: it is only an unseen set)")
    p.add_argument("--methods", default=None, help=argparse_methods_help())
    _unseen_split(p, "all")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", default=None, metavar="S,S,...",
                   help="run the study for each seed: seed k > 0 also draws another train/test split at the paper's sizes "
                        "(0 is the paper's split); the tables add mean ± std over them and the paired comparison "
                        "pools them by demonstration (default: --seed)")
    p.add_argument("--out", type=Path, default=Path("results/compare"), help="folder for tables, JSON and figures")
    p.add_argument("--closed-loop", action="store_true",
                   help="also drive every method's reward in the SMIRL planner on each kind's test drives (smirl drive)")
    p.add_argument("--closed-loop-episodes", type=int, default=None, metavar="N",
                   help="with --closed-loop: the first N test drives of each kind (default all)")
    add_result_file_options(p)
    add_config_options(p, plugins=True)


def compare(args) -> dict:
    from irl.evaluation.experiments import ExperimentConfig, run_side_by_side
    from irl.learning.trainer import available_methods, for_protocol
    from irl.evaluation import figures, tables, whole_dataset
    from roundabout_env.scenario import load_scenario
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO

    t_start = time.perf_counter()
    from irl.results import start_run
    # the code as it is now, not as it may be when the run ends; the closed-loop tables' code only when they run
    code_run = start_run(COMPARE_CODE + (CLOSED_LOOP_CODE if getattr(args, "closed_loop", False) else ()))
    ds, scenarios = dataset_and_scenarios(args)
    kinds = [k.strip().upper() for k in args.kinds.split(",") if k.strip()]
    if not kinds:
        raise ValueError(f"--kinds {args.kinds!r}: no kind given (expected NID, ID or NID,ID)")
    for k in kinds:
        if k not in ("NID", "ID"):
            raise ValueError(f"--kinds: unknown kind {k!r} (expected NID and/or ID)")
    load_plugins(args)
    methods = (tuple(m.strip() for m in args.methods.split(",") if m.strip()) if args.methods
               else available_methods())
    if not methods:
        raise ValueError(f"--methods {args.methods!r}: no method given (available: {', '.join(available_methods())})")
    unknown = [m for m in methods if m not in available_methods()]
    if unknown:
        raise ValueError(f"--methods: unknown {', '.join(unknown)}; available: {', '.join(available_methods())}")
    over = config_overrides(args, methods)
    protocols = tuple(p.strip() for p in args.protocols.split(",") if p.strip())
    cfg = ExperimentConfig(methods=methods, sampler=over["sampler"], method_configs=over["methods"],
                           redistribution=over["redistribution"], seed=args.seed, protocols=protocols,
                           executor=executor_config(args))
    seeds = _seeds(args)
    synthetic = SYNTHETIC_SCENARIO in scenarios

    def seen_for(kind):
        chosen = args.seen_nid if kind == "NID" else args.seen_id
        default = SYNTHETIC_SCENARIO if synthetic else REAL[kind]
        if not chosen and default not in scenarios:
            raise DataError(ds.root, f"no {default}, the paper's {kind} roundabout: choose one with "
                                     f"--seen-{kind.lower()}, or train on every roundabout with --all-files")
        ds.map_path(chosen or default)
        return chosen or default

    loaded = {}

    def scenario(name):
        if name not in loaded:
            loaded[name] = load_scenario(ds, name, progress=not args.quiet)
        return loaded[name]

    plan = plan_text = None
    if getattr(args, "all_files", False):
        plan, plan_text = _plan(args, scenarios, kinds, scenario, seeds, methods, protocols)
        inputs = [(t.kind, t.scenario, t.dset, t.unseen, {n: scenario(n).map for n in (t.scenario, *t.unseen)})
                  for t in plan.trained]
        skipped = plan.skipped
    else:
        if getattr(args, "min_demos", None) is not None:
            raise ValueError("--min-demos goes with --all-files")
        inputs, skipped = _paper_inputs(args, ds, scenarios, kinds, seen_for, scenario)
    # seed k > 0 also draws another train/test split (DemonstrationSet.resplit; 0 is the paper's) and seeds
    # the sampling and every method's fit (TrainingData.seed); every (seed, kind) is an independent job
    jobs = [((kind, seen, split.split("train"), split.split("test"), unseen),
             {"config": replace(cfg, seed=seed), "progress": not args.quiet, "road_maps": maps,
              "log": (lambda s: None) if args.quiet else partial(print, flush=True)})
            for seed in seeds for kind, seen, dset, unseen, maps in inputs for split in [dset.resplit(seed)]]
    done = iter(run_side_by_side(jobs, cfg.executor.workers))
    runs = {seed: [st for _ in inputs for st in next(done)] for seed in seeds}
    for seed in seeds[1:]:   # only the first seed's test samples are drawn (figures); the rest is memory
        for st in runs[seed]:
            st.test, st.test_demos = None, []
    studies = runs[seeds[0]]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # --all-files trains a kind on several roundabouts: their files are told apart by the roundabout
    name = (lambda s: f"{s.kind}_{s.scenario}") if plan else (lambda s: s.kind)
    for s in studies:   # every reward saves itself (JSON; a network also its torch state beside it)
        for m, r in s.rewards.items():
            r = with_hyperparameters(r, for_protocol(cfg.trainer(m), s.protocol))
            s.reward_files[m] = str(r.save(out / f"reward_{name(s)}_{s.protocol}_{m}.json"))
    # the figures are drawn in other processes while this one writes the tables
    jobs = []
    for group in (whole_dataset.groups(studies).values() if plan else [studies]):
        tag = f"_{name(group[0])}" if plan else ""
        jobs += [(figures.learning_curves, (group, out / f"learning_curves{tag}.png")),
                 (figures.med_per_demo, (group, out / f"med_per_demo{tag}.png"))]
    jobs += [(figures.predictions_on_map, (s, loaded[s.scenario].map, out / f"predictions_{name(s)}_{s.protocol}.png"))
             for s in studies]
    with figures.BackgroundFigures(jobs, workers=cfg.executor.workers) as drawing:
        if plan:
            md = whole_dataset.dataset_tables(plan, runs, plan_text)
        else:
            md = tables.all_tables(studies, unseen_split=_split_of(args))
            if len(seeds) > 1:
                md += "\n\n" + tables.seeds_table(runs)
            md += "".join("\n\n" + t for t in (tables.lift_table(runs), tables.paired_table(runs)) if t)
        closed = {}
        if getattr(args, "closed_loop", False):
            from irl.executor import make_executor
            # by name, so that the open-loop tables do not go stale when the planner changes (CLOSED_LOOP_CODE)
            closed_loop_tables = importlib.import_module("irl.rl.drive").closed_loop_tables
            text, closed = closed_loop_tables(studies, None if synthetic else str(ds.root),
                                              make_executor(cfg.executor), not args.quiet, args.closed_loop_episodes)
            md += text
        if skipped:
            md += "\n\nNot evaluated: " + "; ".join(f"{k} ({v})" for k, v in skipped.items())
        write_text(out / "tables.md", md + "\n")
        figs = drawing.wait()
    result = {"data_root": str(ds.root),
              "config": {"methods": list(methods), "seed": seeds[0], "seeds": seeds, "set": list(args.set),
                         "unseen_split": _split_of(args),
                         "method_configs": over["methods"]},
              "studies": [s.to_dict() for s in studies], "skipped": skipped,
              "other_seeds": {seed: [s.to_dict() for s in runs[seed]] for seed in seeds[1:]},
              "plan": plan.to_dict() if plan else None,
              "figures": [str(f) for f in figs], "seconds": time.perf_counter() - t_start}
    write_text(out / "results.json", json.dumps(result, indent=2, default=json_default))
    result["result_file"] = str(write_result_file(args, ds, studies, seeds, md, code_run, closed, None if plan else runs))
    print(md)
    print(f"\nwrote {out}/tables.md, results.json, rewards and figures ({time.perf_counter() - t_start:.0f} s)")
    return result


def _paper_inputs(args, ds, scenarios, kinds, seen_for, scenario):
    """The paper's studies: each kind trained on its one seen roundabout, every other one (or --unseen) unseen."""
    from irl.data.demonstrations import load_demonstrations
    inputs, skipped = [], {}
    for kind in kinds:
        seen = seen_for(kind)
        unseen_names = ([u.strip() for u in args.unseen.split(",")] if args.unseen
                        else [s for s in scenarios if s != seen])
        dset = load_demonstrations(scenario(seen), seen, kind, progress=False)
        unseen = {}
        for u in unseen_names:
            ds.map_path(u)
            try:
                found = load_demonstrations(scenario(u), u, kind, progress=False)
                demos = found.split("test") if _split_of(args) == "test" else found.demos
            except (DataError, ValueError) as e:  # a map that is not a roundabout has no demonstrations
                skipped[f"{kind}:{u}"] = str(e)
                continue
            if demos:
                unseen[u] = demos
            elif found.demos:   # --unseen-split test, and the test split is empty
                skipped[f"{kind}:{u}"] = (f"its {len(found.demos)} {kind} demonstrations are all in the train split "
                                          f"(--unseen-split test; --unseen-split all scores them)")
            else:
                skipped[f"{kind}:{u}"] = f"no {kind} demonstrations under the Foundation rules"
        inputs.append((kind, seen, dset, unseen, {name: scenario(name).map for name in (seen, *unseen)}))
    return inputs, skipped


def _plan(args, scenarios, kinds, scenario, seeds, methods, protocols):
    """The --all-files plan, said before any work (also with --quiet: it is what the run costs)."""
    from irl.data.demonstrations import load_demonstrations
    from irl.evaluation.whole_dataset import plan_dataset
    chosen = [o for o, v in (("--seen-nid", args.seen_nid), ("--seen-id", args.seen_id), ("--unseen", args.unseen))
              if v]
    if _split_of(args) != "all":
        chosen.append("--unseen-split")
    if chosen:
        raise ValueError(f"--all-files trains on every roundabout with every other unseen: drop {', '.join(chosen)}")
    plan = plan_dataset(scenarios, kinds, lambda name, kind: load_demonstrations(scenario(name), name, kind,
                                                                                   progress=False),
                        args.min_demos if args.min_demos is not None else MIN_TRAINING_DEMONSTRATIONS)
    text = plan.describe(protocols, seeds, methods)
    print(text, flush=True)
    return plan, text


def _seeds(args) -> list[int]:
    if not getattr(args, "seeds", None):
        return [args.seed]
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--seeds {args.seeds!r}: expected comma-separated integers, e.g. 0,1,2") from None
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValueError(f"--seeds {args.seeds!r}: expected distinct non-negative integers, e.g. 0,1,2")
    return seeds


def demo(args) -> dict:
    args.data_root = None  # always the embedded synthetic roundabout
    result = compare(args)
    print("\nNext: run it on a real INTERACTION dataset root with\n"
          "  smirl compare --data-root /path/to/INTERACTION --out results/paper\n"
          "(or set INTERACTION_ROOT); `smirl data summary --data-root ...` lists its scenarios and demonstrations.")
    return result


# --- the result file (irl.results) the docs' tables are generated from (`smirl report`) -----------------------

# the code the compare's figures depend on: this module and what it imports (irl.results.code_files), and the
# baselines, which the method registry loads by name; a change there makes its tables stale (`smirl report --check`)
COMPARE_CODE = ("irl/commands/compare.py", "baselines")
# where the methods' default hyperparameters were chosen (the same cross-validation for every method)
TUNING = "benchmarks/bench_tuning.py (results/tuning.json)"


def with_hyperparameters(reward, trainer):
    """The reward with the configuration its trainer fitted it with in its metadata, so that its file says how
    it was made (a reward or trainer that is not a dataclass, e.g. a plugin's, is saved as it is)."""
    config = getattr(trainer, "config", None)
    if not (is_dataclass(reward) and is_dataclass(config) and isinstance(getattr(reward, "metadata", None), Mapping)):
        return reward
    return replace(reward, metadata={**reward.metadata, "hyperparameters": asdict(config), "tuned_by": TUNING})
# what `--closed-loop` adds (imported by name in compare, so that only a closed-loop run depends on it)
CLOSED_LOOP_CODE = ("irl/rl/drive.py",)


def add_result_file_options(p) -> None:
    p.add_argument("--result-name", default=None, metavar="NAME",
                   help="name of the result file the docs are generated from (default: the --out folder's name)")
    p.add_argument("--json-dir", type=Path, default=None, metavar="DIR",
                   help="folder of that result file, NAME.json (default: the --out folder's parent)")


def headline_table(studies, runs: dict | None = None) -> dict:
    """Ours against the paper (Tables I, II; IV for the unseen roundabouts): each method's MED, wins and
    log-likelihood on the seen roundabout's test split, on the paper's protocol (or the first one run). Every
    method of the paper's tables has its rows; ours are "not run" for a method the run left out. With several
    seeds (``runs``: seed -> studies), two more columns: the seen test MED and log-likelihood as mean ± std over
    the seeds (:func:`over_seeds`)."""
    table = _headline_of_first_seed(studies)
    if runs is None or len(runs) < 2:
        return table
    spread = over_seeds(runs)
    table["columns"] += [f"MED ours, seeds {', '.join(map(str, runs))}", "log-lik. ours, over the seeds"]
    for row in table["rows"]:
        row += spread.get((row[1], row[0]), ["not run", "not run"])
    table["note"] += (f"; the last two columns: each seed's mean over its test split, then mean ± std over seeds "
                      f"{', '.join(map(str, runs))} (seed 0 is the paper's split, every other seed its own split, "
                      "samples and fits)")
    return table


def over_seeds(runs: dict) -> dict:
    """(kind, method) -> [MED, log-likelihood] on the seen test split of the headline's protocol, each seed's
    mean (the log-likelihood: sum) over its test split, as mean ± std over the seeds."""
    import numpy as np
    seeds = list(runs)
    first = runs[seeds[0]]
    chosen = "station" if any(s.protocol == "station" for s in first) else first[0].protocol
    out = {}
    for i, s in enumerate(first):
        if s.protocol != chosen:
            continue
        for m in s.seen:
            sums = [runs[seed][i].seen[m].summary() for seed in seeds if m in runs[seed][i].seen]
            med = np.array([x["med"]["mean"] for x in sums], float)
            ll = np.array([np.nan if x.get("log_likelihood") is None else x["log_likelihood"] for x in sums], float)
            out[(s.kind, m)] = [f"{med.mean():.3g} ± {med.std():.2g}",
                                "-" if np.isnan(ll).any() else f"{ll.mean():.1f} ± {ll.std():.1f}"]
    return out


def _headline_of_first_seed(studies) -> dict:
    from irl.evaluation import paper
    protocols = [s.protocol for s in studies]
    chosen = "station" if "station" in protocols else protocols[0]
    rows = []
    for s in (s for s in studies if s.protocol == chosen):
        ref = paper.NID_TABLE if s.kind == "NID" else paper.ID_TABLE
        wins = s.wins(s.seen)["wins"]
        seen = f"{s.scenario} ({s.counts['train']} / {s.counts['test']})"
        for m in [*s.seen, *(m for m in ref if m not in s.seen)]:
            p = ref.get(m, {})
            theirs = [f"{p['med'][0]:.3g} ± {p['med'][1]:.2g}" if "med" in p else "-",
                      str(p["wins"]) if "wins" in p else "-", f"{p['log_likelihood']:.2f}" if p else "-",
                      f"{paper.GENERALIZATION[m][s.kind][1]:.3g}" if m in paper.GENERALIZATION else "-"]
            if m not in s.seen:
                rows.append([m, s.kind, seen, "not run", theirs[0], "not run", theirs[1], "not run", theirs[2],
                             "not run", theirs[3]])
                continue
            sm = s.seen[m].summary()
            unseen = [evs[m].summary()["med"]["mean"] for evs in s.unseen.values() if m in evs]
            rows.append([m, s.kind, seen, f"{sm['med']['mean']:.3g} ± {sm['med']['std']:.2g}", theirs[0],
                         "-" if wins.get(m) is None else f"{wins[m]} / {s.counts['test']}", theirs[1],
                         f"{sm['log_likelihood']:.2f}", theirs[2],
                         f"{sum(unseen) / len(unseen):.3g}" if unseen else "-", theirs[3]])
    return {"columns": ["method", "kind", "seen roundabout (train / test)", "MED ours", "MED paper", "wins ours",
                        "wins paper", "log-lik. ours", "log-lik. paper", "MED unseen ours (mean over roundabouts)",
                        "MED unseen paper"],
            "rows": rows,
            "note": f"{chosen} protocol; MED in m as the paper writes it (||P_gt - P_pred||_2 / N), mean ± std over "
                    "the test demonstrations; wins: test demonstrations where the method's likelihood of the human's "
                    "trajectory is the highest among the methods run; log-likelihood summed over the test split"}


def markdown_tables(md: str) -> dict:
    """The compare's Markdown tables (tables.md) as result tables, each named by its bold title's slug."""
    import re
    out, title = {}, ""
    for block in md.split("\n\n"):
        lines = block.strip().splitlines()
        if lines and lines[0].startswith("**"):
            title = block.strip()
        if len(lines) < 2 or not lines[-1].startswith("| "):
            continue
        table = [ln for ln in lines if ln.startswith("| ")]
        cells = [[c.strip() for c in ln.strip()[1:-1].split(" | ")] for ln in table]
        bold = re.match(r"\*\*(.+?)\*\*", title)
        head = re.match(r"[^.:]+", bold.group(1)).group(0) if bold else "table"
        if head in ("NID", "ID") and bold:   # "NID: each method's own prediction": the kind alone says too little
            head = bold.group(1)
        slug = re.sub(r"[^a-z0-9]+", "-", head.lower()).strip("-")
        name, i = slug, 2
        while name in out:
            name, i = f"{slug}-{i}", i + 1
        out[name] = {"columns": cells[0], "rows": [r for r in cells[2:] if len(r) == len(cells[0])],
                     "note": re.sub(r"\s+", " ", title.replace("**", ""))}
    return out


def write_result_file(args, ds, studies, seeds, md: str, code_run, closed: dict | None = None,
                      runs: dict | None = None) -> Path:
    """``<--json-dir>/<--result-name>.json``: the headline table and every table of tables.md."""
    from irl.results import write_result
    out = Path(args.out)
    scenarios = sorted({s.scenario for s in studies} | {u for s in studies for u in s.unseen})
    return write_result(args.result_name or out.resolve().name,
                        {"headline": headline_table(studies, runs), **markdown_tables(md), **(closed or {})},
                        run=code_run, seeds=seeds,
                        data={"root": Path(ds.root).name, "scenarios": scenarios},
                        out_dir=args.json_dir or out.resolve().parent)
