"""``smirl drive``: policies in closed loop on a scenario's test episodes, one table of driving metrics."""
from __future__ import annotations

import json
import time
from pathlib import Path

from irl.commands import add_common, add_executor, executor_config

REAL = {"NID": "DR_USA_Roundabout_SR", "ID": "DR_USA_Roundabout_FT"}
DEFAULT_POLICIES = "log,idm,planner:SMIRL,planner:Uniform"


def register(sub) -> None:
    p = sub.add_parser("drive", help="run policies in closed loop on a scenario's test episodes (driving metrics)")
    add_common(p)
    p.add_argument("--policies", default=DEFAULT_POLICIES,
                   help="comma-separated: log, idm, planner:METHOD (SMIRL, CIOC, Opt-IRL, GCL, Uniform), ppo:PATH, "
                        f"gcl-policy:PATH (default {DEFAULT_POLICIES})")
    p.add_argument("--agents", choices=("log", "idm", "log_then_idm"), default="idm",
                   help="the other vehicles: replayed, reactive (default) or replayed until the ego comes near")
    p.add_argument("--episodes", choices=("NID", "ID"), default=None,
                   help="whose test egos drive (default: NID on SR, ID elsewhere)")
    p.add_argument("--windows", action="store_true",
                   help="drive the demonstration windows instead of the egos' whole recorded drives")
    p.add_argument("--split", choices=("test", "train", "all"), default="test")
    p.add_argument("--rewards", type=Path, default=None, metavar="DIR",
                   help="a `smirl compare --out` folder: the planners' rewards reward_<kind>_<protocol>_<METHOD>.json")
    p.add_argument("--train", action="store_true", help="learn the planners' rewards first (a compare of those methods)")
    p.add_argument("--protocol", choices=("free", "station"), default="free",
                   help="which protocol's rewards the planners use (default free: a planner does not know the goal)")
    p.add_argument("--max-episodes", type=int, default=None, metavar="N")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-budget", type=float, default=1.5,
                   help="episode length as a multiple of the human's drive (default 1.5)")
    p.add_argument("--decision-period", type=int, default=5, help="planner: policy steps (0.1 s) between decisions")
    p.add_argument("--privileged-future", action="store_true",
                   help="PRIVILEGED: the planner plans against the logged future of replayed agents (labelled)")
    p.add_argument("--gifs", type=int, default=0, metavar="N", help="GIFs of the first N episodes of every policy")
    p.add_argument("--figure-episodes", type=int, default=4, metavar="N")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: the CPU count)")
    p.add_argument("--out", type=Path, default=Path("results/drive"), help="folder for the table, JSON, figure, GIFs")
    p.add_argument("--result-name", default=None, metavar="NAME",
                   help="also write the result file NAME.json the docs are generated from (in --json-dir)")
    p.add_argument("--json-dir", type=Path, default=Path("results"), metavar="DIR")
    add_executor(p)
    p.set_defaults(func=drive)


def drive(args) -> dict:
    from irl.learning.trainer import available_methods
    from irl.rl import drive as dr
    from irl.rl.planner import PlannerConfig
    from irl.commands import dataset_and_scenarios

    t0 = time.perf_counter()
    methods = tuple(available_methods())
    policies = dr.parse_policies(args.policies, methods)
    if args.max_episodes is not None and args.max_episodes < 1:
        raise ValueError(f"--max-episodes {args.max_episodes}: must be >= 1")
    if args.time_budget <= 0:
        raise ValueError(f"--time-budget {args.time_budget}: must be > 0")
    root = None
    if args.data_root:
        ds, _ = dataset_and_scenarios(args)
        root = str(ds.root)
    kind = args.episodes or ("NID" if (args.scenario or "").endswith("_SR") or root is None else "ID")
    if root is None:
        from roundabout_env.synthetic import SYNTHETIC_SCENARIO
        scenario = SYNTHETIC_SCENARIO
    else:
        scenario = args.scenario or REAL[kind]
    if root is not None and args.scenario is None:
        ds.map_path(scenario)
    planners = [p.arg for p in policies if p.kind == "planner"]
    rewards = _rewards(args, kind, planners, root, scenario)
    config = dr.DriveConfig(data_root=root, scenario=scenario, kind=kind, episodes=kind if args.windows else "drive",
                            split=args.split, agents=args.agents, seed=args.seed, time_budget=args.time_budget,
                            planner=PlannerConfig(decision_period=args.decision_period,
                                                  privileged_future=args.privileged_future))
    n = dr.episode_count(config)
    episodes = list(range(n if args.max_episodes is None else min(n, args.max_episodes)))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    gifs = {(p.name, e): str(out / f"{p.name.replace(':', '_').replace('/', '_')}_episode{e}.gif")
            for p in policies for e in episodes[: args.gifs]}
    from irl.executor import make_executor
    rows = dr.drive(config, policies, rewards, episodes, make_executor(executor_config(args)),
                    progress=not args.quiet, gifs=gifs, scoring=rewards.get("SMIRL"))
    summ = dr.summary(rows)
    tables = {"drive": dr.table(summ)}
    title = (f"Closed loop on {scenario} ({'windows' if args.windows else 'whole drives'} of the {kind} "
             f"{args.split} egos, {len(episodes)} episodes, agents {args.agents})")
    md = dr.markdown(tables["drive"], title)
    tables["terminations"] = dr.terminations_table(rows)
    md += "\n" + dr.markdown(tables["terminations"], "How the episodes ended")
    planner_names = [p.name for p in policies if p.kind == "planner"]
    if "planner:SMIRL" in planner_names:
        for other in planner_names:
            if other != "planner:SMIRL":
                pr = dr.paired(rows, "planner:SMIRL", other)
                if pr and pr["rows"]:
                    key = "paired_" + other.split(":")[1].lower().replace("-", "_")
                    tables[key] = dr.paired_table(pr)
                    md += "\n" + dr.markdown(tables[key], f"planner:SMIRL against {other}, paired")
    from roundabout_env.cache import write_text
    write_text(out / "drive.md", md)
    figs = []
    if rows:
        env, _ = dr._env_for(dr.Task(config, dr.PolicySpec("log"), None, None, 0), render=False)
        road_map = env.unwrapped.road_map
        figs.append(str(dr.figure(rows, road_map, out / "drive.png", episodes[: args.figure_episodes])))
    result = {"config": dr.config_dict(config), "policies": [p.name for p in policies], "rewards": rewards,
              "summary": summ, "episodes": dr.json_rows(rows), "figures": figs + list(gifs.values()),
              "seconds": time.perf_counter() - t0}
    write_text(out / "drive.json", json.dumps(result, indent=1, default=_plain))
    if args.result_name:
        from irl.results import write_result
        code = ["irl/rl/planner.py", "irl/rl/drive.py", "irl/commands/drive.py", "roundabout_env/env",
                "irl/sampler"]
        path = write_result(args.result_name, tables, code=code, seeds=[args.seed], out_dir=args.json_dir,
                            data={"root": Path(root).name if root else None, "scenario": scenario,
                                  "episodes": len(episodes)})
        result["result_file"] = str(path)
    print(md)
    print(f"wrote {out}/drive.md, drive.json, drive.png{' and GIFs' if gifs else ''} "
          f"({time.perf_counter() - t0:.0f} s)")
    return {k: v for k, v in result.items() if k != "episodes"}


def _plain(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON: {type(o).__name__}")


def _rewards(args, kind: str, planners: list[str], root, scenario: str) -> dict[str, str]:
    """method -> reward file: from --rewards, or learned first with --train (SMIRL's is also the learned return's)."""
    if not planners and not args.rewards and not args.train:
        return {}
    if args.train and args.rewards:
        raise ValueError("--rewards and --train: give one (a compare folder, or learn the rewards first)")
    folder = args.rewards
    wanted = list(dict.fromkeys(planners + ["SMIRL"]))
    if args.train:
        from irl.cli import build_parser
        folder = Path(args.out) / "rewards"
        argv = ["compare", "--kinds", kind, "--methods", ",".join(wanted), "--protocols", args.protocol,
                "--out", str(folder), "--json-dir", str(folder), "--seed", str(args.seed)]
        if root:
            argv += ["--data-root", root, f"--seen-{kind.lower()}", scenario, "--unseen", scenario]
        if args.quiet:
            argv.append("--quiet")
        sub = build_parser().parse_args(argv)
        sub.func(sub)
    if folder is None:
        raise ValueError(f"planners {', '.join('planner:' + m for m in planners)} need rewards: --rewards DIR "
                         "(a `smirl compare --out` folder) or --train")
    out = {}
    for m in wanted:
        path = Path(folder) / f"reward_{kind}_{args.protocol}_{m}.json"
        if path.is_file():
            out[m] = str(path)
        elif m in planners:
            raise ValueError(f"--rewards {folder}: no {path.name} for planner:{m} (a `smirl compare --out` folder "
                             f"with the {kind} {args.protocol} rewards of {m}?)")
    return out
