"""Every method's lift over the no-learning reward (Uniform) and SMIRL's paired comparison against every other
row, from the per-demonstration values a `smirl compare` run saved in its results.json (every seed's), as the
compare's own tables print them; ``--json-dir`` writes them as the result file ``--name`` for the docs.

    PYTHONPATH=$PWD python -m irl.cli compare --data-root ../shared/interaction --methods SMIRL,Uniform \
        --seeds 0,1,2 --out /tmp/compare_lift
    PYTHONPATH=$PWD python benchmarks/bench_lift.py /tmp/compare_lift/results.json --json-dir results
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from irl.evaluation.experiments import StudyResult
from irl.evaluation.tables import titled_table, paired_results
from irl.results import write_result

CODE = ["benchmarks/bench_lift.py", "irl/evaluation", "irl/learning", "irl/sampler", "irl/commands/compare.py",
        "irl/data/demonstrations.py", "roundabout_env/features.py"]


def _evaluations(rows: dict) -> dict:
    """Per-demonstration MED and log-likelihood (None: no likelihood, the Closest oracle) by method."""
    return {m: SimpleNamespace(med=np.asarray(e["per_demo"]["med"], float),
                               log_likelihood=np.array([np.nan if v is None else v
                                                        for v in e["per_demo"]["log_likelihood"]], float))
            for m, e in rows.items()}


def study_of(d: dict) -> StudyResult:
    """The parts of a study the paired tables read, from its results.json entry."""
    st = StudyResult(d["kind"], d["scenario"], tuple(d["features"]), d["counts"], protocol=d["protocol"])
    st.seen, st.nulls, st.test_keys = _evaluations(d["seen"]), _evaluations(d.get("nulls", {})), list(d["test_keys"])
    return st


def runs_of(result: dict) -> dict[int, list]:
    seeds = result["config"]["seeds"]
    runs = {seeds[0]: [study_of(d) for d in result["studies"]]}
    runs.update({int(s): [study_of(d) for d in studies] for s, studies in result.get("other_seeds", {}).items()})
    return runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", type=Path, help="a `smirl compare` run's results.json")
    ap.add_argument("--json-dir", type=Path, default=None)
    ap.add_argument("--name", default="lift_over_uniform", help="result file name (default lift_over_uniform)")
    args = ap.parse_args()
    try:
        result = json.loads(args.results.read_text())
        runs = runs_of(result)
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"bench_lift: {args.results} is not a results.json of `smirl compare` with test keys ({e})")
    tables = paired_results(runs)
    for key, title in (("lift_over_uniform", "Lift over Uniform (no learning)"),
                       ("paired", "Paired comparison: SMIRL against every other row")):
        print(titled_table(title, tables.get(key)) + "\n")
    if args.json_dir:
        print("wrote", write_result(args.name, tables, code=CODE, seeds=sorted(runs),
                                    data={"root": Path(result["data_root"]).name,
                                          "methods": result["config"]["methods"]},
                                    out_dir=args.json_dir,
                                    extra={"compare_config": result["config"], "compare_results": str(args.results)}))


if __name__ == "__main__":
    main()
