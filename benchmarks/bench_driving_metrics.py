"""The driving metrics of the recorded humans: the log-replaying ego's episode metrics, and how far the
recorded drivers' footprint corners leave each map's drivable area (the evidence of the default
``offroad_corner_margin``; the training split only).

    PYTHONPATH=$PWD python benchmarks/bench_driving_metrics.py --data-root ../shared/interaction --json-dir results/

Prints two tables (and writes ``driving_metrics.json`` with ``--json-dir``):
- ``corners``: per scenario and episode kind, on the training split, the share of recorded drives with a corner
  more than 0.5 / 1.0 / 1.5 m outside the lanelets, and the largest excursion;
- ``human``: per scenario and kind, on the test split, the log-replaying ego's metrics (the human drives
  the metrics are meant to pass): footprint off-road, wrong-way, comfort, the least gap and time to collision.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import gymnasium
import numpy as np
import shapely
from tqdm.auto import tqdm

from roundabout_env.env.metrics import footprint
from roundabout_env.kinematics import kinematics
from roundabout_env.registration import ENV_ID, register_envs

CASES = (("DR_USA_Roundabout_FT", "ID"), ("DR_USA_Roundabout_FT", "NID"), ("DR_USA_Roundabout_SR", "NID"))


def make_env(root: Path, scenario: str, kind: str, split: str):
    """The whole drives of the ``kind`` egos of ``split`` (what closed-loop evaluation drives)."""
    return gymnasium.make(ENV_ID, config={"data_root": str(root), "scenario": scenario, "episodes": "drive",
                                          "drive_of": kind, "split": split, "terminate_on_offroad": False})


def excursions(env) -> tuple[np.ndarray, np.ndarray]:
    """Per recorded drive, the largest distance [m] outside the drivable area of a footprint corner and of
    the centre."""
    u = env.unwrapped
    area = u.network.area
    corners, centres = [], []
    for d in u.demonstrations:
        c = footprint(d.xy, kinematics(d.xy).heading, d.length, d.width).reshape(-1, 2)
        corners.append(float(shapely.distance(area, shapely.points(c)).max()))
        centres.append(float(shapely.distance(area, shapely.points(d.xy)).max()))
    return np.asarray(corners), np.asarray(centres)


def human_metrics(env, label: str) -> list[dict]:
    """The episode metrics of the ego replaying the human's log, on every episode of the env."""
    u = env.unwrapped
    rows = []
    for e in tqdm(range(len(u.demonstrations)), desc=label, leave=False):
        env.reset(seed=0, options={"episode": e})
        while True:
            _, _, term, trunc, info = env.step(u.log_action())
            if term or trunc:
                rows.append(info["metrics"])
                break
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-root", type=Path, default=Path("../shared/interaction"))
    ap.add_argument("--json-dir", type=Path, default=None, help="write driving_metrics.json here")
    args = ap.parse_args(argv)
    register_envs()
    corners, human = [], []
    for scenario, kind in CASES:
        ex, centre = excursions(make_env(args.data_root, scenario, kind, "train"))
        corners.append([scenario, kind, len(ex), *(round(float((ex > m).mean()), 3) for m in (0.5, 1.0, 1.5, 2.0)),
                        round(float(ex.max()), 2), round(float(centre.max()), 2)])
        rows = human_metrics(make_env(args.data_root, scenario, kind, "test"), f"{scenario} {kind}")
        col = {k: np.array([r[k] for r in rows], float) for k in (
            "offroad", "wrong_way", "max_wrong_way_progress_m", "ego_is_comfortable", "min_gap_m",
            "min_time_to_collision_s", "max_speed_limit_excess", "collision")}
        human.append([scenario, kind, len(rows), int(col["collision"].sum()), int(col["offroad"].sum()),
                      int(col["wrong_way"].sum()), round(float(col["max_wrong_way_progress_m"].max()), 2),
                      int(col["ego_is_comfortable"].sum()), round(float(np.median(col["min_gap_m"])), 2),
                      int(np.sum(col["min_time_to_collision_s"] < 0.95)),
                      round(float(col["max_speed_limit_excess"].max()), 2)])
    tables = {
        "corners": {"columns": ["scenario", "kind", "drives (train)", "share > 0.5 m", "share > 1.0 m",
                                "share > 1.5 m", "share > 2.0 m", "largest [m]", "largest, centre [m]"],
                    "rows": corners,
                    "note": "recorded drivers' whole drives: footprint corners (and centres) outside the drivable "
                            "area (the lanelets and the road beyond the map's open ends), training split"},
        "human": {"columns": ["scenario", "kind", "episodes (test)", "collisions", "off-road", "wrong-way",
                              "largest wrong-way [m / 1 s]", "comfortable", "median min gap [m]",
                              "min TTC < 0.95 s", "largest speed excess [m/s]"], "rows": human,
                  "note": "the ego replaying the human's whole drive, agents replayed (agents.mode log)"},
    }
    for name, t in tables.items():
        print(f"\n{name}: {t['note']}")
        print(" | ".join(t["columns"]))
        for r in t["rows"]:
            print(" | ".join(str(x) for x in r))
    if args.json_dir is not None:
        from irl.results import write_result
        path = write_result("driving_metrics", tables, code=["roundabout_env/env", "benchmarks/bench_driving_metrics.py"],
                            data={"root": str(args.data_root), "cases": [list(c) for c in CASES]}, seeds=[0],
                            out_dir=args.json_dir)
        print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
