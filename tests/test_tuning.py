"""benchmarks/bench_tuning.py: the same number of valid trials for every method, the choice rule, one fold's fit."""
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_tuning  # noqa: E402
from bench_tuning import TRIALS, choose, label, summarise  # noqa: E402
from irl.learning.trainer import make_trainer  # noqa: E402


def test_every_method_has_the_same_number_of_trials_each_a_real_change_of_its_defaults():
    assert set(TRIALS) == {"SMIRL", "CIOC", "Opt-IRL", "GCL"} and len({len(t) for t in TRIALS.values()}) == 1
    for method, trials in TRIALS.items():
        assert trials[0] == {}
        configs = [asdict(make_trainer(method, over).config) for over in trials]   # typos are refused here
        assert all(c != configs[0] for c in configs[1:]), method
    assert label({}) == "default" and label({"forward": {"goal_weight": 10.0}, "l1": 0}) == "forward.goal_weight=10.0, l1=0"


def _rows(deltas: dict) -> dict:
    """(kind, "CIOC", trial) rows over 40 demonstrations: the defaults' MED 1 m (NID) / 0.1 m (ID), each trial
    shifted by its (kind -> shift) with a small spread."""
    rng = np.random.default_rng(0)
    rows = {}
    for kind, base in (("NID", 1.0), ("ID", 0.1)):
        med0 = base + rng.uniform(0, 0.1 * base, 40)
        for trial in range(len(TRIALS["CIOC"])):
            shift = 0.0 if trial == 0 else deltas[trial].get(kind, 0.0)
            noise = 0.0 if trial == 0 else rng.normal(0, 0.002 * base, 40)
            rows[kind, "CIOC", trial] = {"keys": [f"d{i}" for i in range(40)], "med": med0 + shift * base + noise}
    return rows


@pytest.mark.parametrize("deltas, chosen", [
    ({1: {}, 2: {}}, 0),                                         # nothing better: the defaults stay
    ({1: {"NID": -0.05}, 2: {}}, 1),                             # better on one kind, the same on the other
    ({1: {"NID": -0.05, "ID": 0.05}, 2: {}}, 0),                 # better on one, worse on the other: not taken
    ({1: {"NID": -0.02}, 2: {"NID": -0.05, "ID": -0.01}}, 2),    # the larger relative gain over both kinds
    ({1: {"ID": -0.0001}, 2: {}}, 0),                            # within the noise: the defaults stay
])
def test_a_trial_replaces_the_defaults_only_when_clearly_better_and_nowhere_worse(deltas, chosen):
    assert choose(_rows(deltas), "CIOC", ["NID", "ID"]) == chosen


def test_one_fold_fit_is_scored_on_exactly_its_held_out_demonstrations():
    from irl.data.demonstrations import load_demonstrations
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    from roundabout_env.scenario import load_scenario
    from bench_ablations import cv_folds
    sc = load_scenario(default_root(), SYNTHETIC_SCENARIO, progress=False)
    train = load_demonstrations(sc, sc.name, "NID", progress=False).split("train")[:12]
    (fit, held), _ = cv_folds(train, 2)
    bench_tuning._JOBS = [{"kind": "NID", "scenario": sc.name, "method": "SMIRL", "trial": 2, "overrides": TRIALS["SMIRL"][2],
                           "fit": fit, "held": held, "seed": 0, "road_maps": {sc.name: sc.map}}]
    try:
        r = bench_tuning.run_job(0)
    finally:
        bench_tuning._JOBS = []
    assert r["keys"] == [d.key for d in held] and len(r["med"]) == len(held) == len(r["loglik"])
    assert np.isfinite(r["med"]).all() and (np.asarray(r["loglik"]) < 0).all() and r["converged"]
    rows = summarise([r])
    assert rows["NID", "SMIRL", 2]["keys"] == sorted(d.key for d in held)
