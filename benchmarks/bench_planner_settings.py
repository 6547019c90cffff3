"""The SMIRL planner's settings on the TRAINING drives (the test drives are never read): one row per setting.

    PYTHONPATH=. python benchmarks/bench_planner_settings.py [--data-root ../shared/interaction]
        [--scenario DR_USA_Roundabout_FT] [--kind ID] [--reward results/compare/reward_ID_free_SMIRL.json]
        [--settings "default;max_offset=2;a_lat_styles=1.8,3"] [--max-episodes N] [--workers 2] [--json-dir results]

Each setting is the default ``PlannerConfig`` with the named fields changed (``field=value``, tuples as
comma-separated values, settings separated by ``;``); every row drives the same whole recorded drives of the
kind's training egos with reactive agents and the same seed, so the rows differ by the setting alone. Prints goal
reached, off-road, at-fault collisions, ADE, comfort and how the drives ended (``irl.rl.drive``'s columns) and, with
--json-dir, writes planner_settings.json. The default settings should lead or tie; a row that beats them is a
candidate default (checked on these drives, then reported on the test drives by ``smirl drive``). Does not assert.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from irl.executor import ExecutorConfig, make_executor
from irl.rl.drive import DriveConfig, PolicySpec, drive, episode_count, summary, terminations_table
from irl.rl.planner import PlannerConfig
from roundabout_env.configs import ConfigError, merge_config, parse_assignments

# a second, faster lateral style; a wider corridor; a shorter approach to the route; a 5 s horizon
DEFAULT_SETTINGS = "default;a_lat_styles=1.8,3.0;max_offset=2.0;approach_length=2.0;horizon=50"
CODE = ["benchmarks/bench_planner_settings.py", "irl/rl/drive.py", "irl/rl/planner.py", "roundabout_env/env",
        "irl/sampler"]


def parse_setting(text: str) -> dict:
    """``"field=value field=value"`` of one setting (``default``: none changed) as PlannerConfig overrides,
    typed and validated as ``--set`` values are (``roundabout_env.configs``)."""
    items = [t for t in text.split() if t != "default"]
    try:
        over = parse_assignments([f"planner.{t}" for t in items], {"planner": PlannerConfig()}).get("planner", {})
        config = merge_config(PlannerConfig(), over, "planner")
    except ConfigError as e:
        raise SystemExit(f"--settings entry {text.strip()!r}: {e}") from None
    return {name: getattr(config, name) for name in over}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data-root", default="../shared/interaction")
    p.add_argument("--scenario", default="DR_USA_Roundabout_FT")
    p.add_argument("--kind", default="ID", choices=("NID", "ID"))
    p.add_argument("--reward", default="results/compare/reward_ID_free_SMIRL.json")
    p.add_argument("--settings", default=DEFAULT_SETTINGS, help="settings separated by ';' (fields by spaces)")
    p.add_argument("--max-episodes", type=int, default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--json-dir", type=Path, default=None)
    args = p.parse_args()
    if not Path(args.reward).is_file():
        raise SystemExit(f"--reward {args.reward}: no such file (a `smirl compare --out` folder's reward file)")
    settings = {text.strip(): parse_setting(text) for text in args.settings.split(";") if text.strip()}
    from irl.results import start_run, write_result
    run = start_run(CODE)   # stamped with the code the drives run, whatever is edited meanwhile
    executor = make_executor(ExecutorConfig(workers=args.workers))
    rows, driven_all = [], []
    n = None
    for name, over in settings.items():
        config = DriveConfig(data_root=args.data_root, scenario=args.scenario, kind=args.kind, split="train",
                             planner=PlannerConfig(**over))
        n = n or episode_count(config)
        count = n if args.max_episodes is None else min(n, args.max_episodes)
        t0 = time.perf_counter()
        driven = drive(config, [PolicySpec("planner", "SMIRL")], {"SMIRL": args.reward}, list(range(count)),
                       executor, progress=True)
        s = summary(driven)["planner:SMIRL"]
        cell = lambda key, d=1: f"{s[key]['mean']:.{d}f} ± {s[key]['se']:.{d}f}"
        rows.append([name, str(count), cell("reached_goal"), cell("offroad"), str(s["at_fault_collisions"]),
                     cell("ade", 2), cell("ego_is_comfortable")])
        driven_all += [{**r, "policy": name} for r in driven]   # one terminations row per setting
        print(f"{name}: goal {rows[-1][2]} %, off-road {rows[-1][3]} %, at fault {rows[-1][4]}, ADE {rows[-1][5]} m "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    ends = terminations_table(driven_all)
    tables = {"settings": {"columns": ["setting", "episodes", "goal reached %", "off-road %", "at-fault collisions",
                                       "ADE m", "comfortable %"], "rows": rows,
                           "note": f"planner:SMIRL on the whole drives of {args.scenario}'s {args.kind} training "
                                   f"egos, reactive agents, seed 0, reward {Path(args.reward).name}; mean ± standard "
                                   "error over the drives; each row the default PlannerConfig with the named fields changed"},
              "terminations": {"columns": ["setting", *ends["columns"][1:]], "rows": ends["rows"],
                               "note": "how the drives of each setting ended (as smirl drive's terminations table)"}}
    for key, tab in tables.items():
        print("\n| " + " | ".join(tab["columns"]) + " |")
        for r in tab["rows"]:
            print("| " + " | ".join(r) + " |")
    if args.json_dir:
        path = write_result("planner_settings", tables, run=run, seeds=[0], out_dir=args.json_dir,
                            data={"root": Path(args.data_root).name, "scenario": args.scenario, "split": "train",
                                  "episodes": n})
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
