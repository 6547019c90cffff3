"""Critical gap and follow-up time of the recorded drivers at every merge of FT and SR, by maximum likelihood
(Troutbeck's estimator, :func:`roundabout_env.gaps.troutbeck_mle`), beside the HCM's values.

    PYTHONPATH=. python benchmarks/bench_gap_acceptance.py [--data-root ../shared/interaction] [--json-dir results]

No test data: the entering drivers that are the ego or the other vehicle of a test-split demonstration (NID and
ID of the scenario), or that enter during a test-split demonstration's window in the same file, are left out.
The pooled FT + SR estimate is the default of ``agents.critical_gap`` / ``agents.follow_up_time``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from roundabout_env.gaps import ConflictLines, entering, estimate, follow_ups, gap_events, passings
from roundabout_env.kinematics import DT

SCENARIOS = ("DR_USA_Roundabout_FT", "DR_USA_Roundabout_SR")
HCM = {"HCM 6th ed.": (5.0, 2.6), "HCM 2010": (5.2, 3.2)}


def test_windows(scenario) -> tuple[set, dict]:
    """(test tracks as (file, track id), per file the (first, last) frames of test demonstrations)."""
    from irl.data.demonstrations import load_demonstrations
    tracks, windows = set(), {}
    for kind in ("NID", "ID"):
        for d in load_demonstrations(scenario, scenario.name, kind, progress=False).split("test"):
            tracks.add((d.file_index, d.track_id))
            if d.interaction is not None:
                tracks.add((d.file_index, int(d.interaction.other_id)))
            windows.setdefault(d.file_index, []).append((int(d.frames[0]), int(d.frames[-1])))
    return tracks, windows


def recorded_drivers(scenario, exclude: tuple[set, dict] | None = None):
    """Entering drivers (EnteringDriver) and follow-up headways of every file of a loaded Scenario."""
    lines = ConflictLines.of(scenario.map)
    drivers, follow = [], []
    for rec in scenario.files:
        circ: dict[int, list[float]] = {}
        entries, owners = [], []
        t_end = 0.0
        for tr in rec.tracks:
            t, xy, h = tr.t, tr.kin.xy, tr.kin.heading
            t_end = max(t_end, float(t[-1]))
            for m, times in passings(lines, t, xy, h).items():
                circ.setdefault(m, []).extend(times)
            for e in entering(lines, t, xy, h):
                entries.append(e)
                owners.append(tr.track_id)
        events = gap_events(circ, entries, t_end)
        follow += follow_ups(events, circ)
        for ev, tid in zip(events, owners):
            if exclude is not None:
                tracks, windows = exclude
                f = int(round(ev.passes / DT))
                if (rec.file.index, tid) in tracks or any(a <= f <= b for a, b in windows.get(rec.file.index, [])):
                    continue
            drivers.append(ev)
    return drivers, follow


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-root", default=str(Path(__file__).resolve().parents[1] / ".." / "shared" / "interaction"))
    ap.add_argument("--json-dir", default=None, help="write the result file gap_acceptance.json here")
    args = ap.parse_args()
    from roundabout_env.scenario import load_scenario
    rows, pooled_d, pooled_f = [], [], []
    for name in SCENARIOS:
        sc = load_scenario(args.data_root, name)
        d, f = recorded_drivers(sc, test_windows(sc))
        pooled_d += d
        pooled_f += f
        e = estimate(d, f)
        rows.append([name, e.drivers, round(e.critical_gap, 2), round(e.median_gap, 2), round(e.follow_up, 2),
                     e.follow_up_pairs])
    e = estimate(pooled_d, pooled_f)
    rows.append(["FT + SR (the default)", e.drivers, round(e.critical_gap, 2), round(e.median_gap, 2),
                 round(e.follow_up, 2), e.follow_up_pairs])
    for name, (tc, tf) in HCM.items():
        rows.append([name, "", tc, "", tf, ""])
    header = ["source", "entering drivers", "critical gap mean [s]", "critical gap median [s]",
              "follow-up time [s]", "follow-up pairs"]
    print(" | ".join(header))
    for r in rows:
        print(" | ".join(str(x) for x in r))
    if args.json_dir:
        from irl.results import write_result
        path = write_result("gap_acceptance", {"estimates": {"columns": header, "rows": rows}},
                            code=["roundabout_env/gaps.py", "benchmarks/bench_gap_acceptance.py"],
                            data=list(SCENARIOS), seeds=[0], out_dir=args.json_dir)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
