"""`smirl compare` with every method, the null rows and two seeds on the embedded data (small): every table
carries the nulls, the lift over Uniform and the paired comparison; seed 1 tests another split."""
import json
import sys
from pathlib import Path

import pytest

from irl.cli import main
from roundabout_env.synthetic import default_root

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

# GCL is left out: its PPO and demonstration replay cost ~30 s a seed, and the tables know a method only by its
# name and scores, so the baselines that fit in seconds stand for every method here
METHODS = ("SMIRL", "Uniform", "CIOC", "Opt-IRL")


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    # the baselines cut short (a few iterations): the test is about the tables' rows, not the fits
    sets = ["redistribution.n_samples=100", "Opt-IRL.max_iter=3", "CIOC.max_outer=1", "CIOC.max_inner=5"]
    code = main(["compare", "--data-root", str(default_root()), "--kinds", "NID", "--protocols", "station",
                 "--methods", ",".join(METHODS), "--seeds", "0,1", "--quiet", "--out", str(out),
                 *(a for s in sets for a in ("--set", s))])
    assert code == 0
    return (out / "tables.md").read_text(), json.loads((out / "results.json").read_text())


def _section(md: str, title: str) -> str:
    found = [p for p in md.split("\n\n**") if p.lstrip("*").startswith(title)]
    assert found, f"no table {title!r}"
    return "\n\n".join(found)


def _rows(section: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in section.splitlines()
            if line.startswith("|") and "---" not in line][1:]


def test_tables_carry_the_null_rows_beside_every_method(compared):
    md, _ = compared
    for title in ("Table I (NID)", "Tables IV and V"):
        text = _section(md, title)
        for row in ("Uniform", "Random (expected)", "Closest (floor)", "CIOC", "Opt-IRL"):
            assert row in text, f"{row} missing from {title}"
    closest = [r for r in _rows(_section(md, "Table I (NID)")) if r[0] == "Closest (floor)"][0]
    assert closest[-1] == "-"   # an oracle has no likelihood


def test_lift_and_paired_tables_name_every_other_row(compared):
    md, result = compared
    lift = _rows(_section(md, "Lift over Uniform"))
    assert {r[1] for r in lift} == {"SMIRL", "CIOC", "Opt-IRL", "Random (expected)", "Closest (floor)"}
    paired = _rows(_section(md, "Paired comparison: SMIRL"))
    assert {r[1] for r in paired} == {"Uniform", "CIOC", "Opt-IRL", "Random (expected)", "Closest (floor)"}
    n_test = result["studies"][0]["counts"]["test"]
    for r in lift + paired:   # pooled over two splits: at least one split's demonstrations, at most all of both
        assert n_test <= int(r[2]) <= 2 * n_test
        lo, hi = (float(x) for x in r[3].split("[")[1].rstrip("]").split(","))
        assert lo <= float(r[3].split(" ")[0]) <= hi
    closest = [r for r in paired if r[1] == "Closest (floor)"][0]
    assert float(closest[3].split(" ")[0]) >= 0 and closest[5] == "-"   # nobody beats the floor


def test_seed_one_draws_another_split(compared):
    _, result = compared
    first, other = result["studies"][0], result["other_seeds"]["1"][0]
    assert len(first["test_keys"]) == len(other["test_keys"]) and set(first["test_keys"]) != set(other["test_keys"])
    assert first["nulls"]["Random"]["summary"]["log_likelihood"] < 0


def test_bench_lift_rebuilds_the_paired_tables_from_results_json(compared):
    from bench_lift import runs_of
    from irl.evaluation.tables import paired_results, titled_table
    md, result = compared
    tables = paired_results(runs_of(result))
    assert titled_table("Lift over Uniform (no learning)", tables["lift_over_uniform"]) in md
    assert titled_table("Paired comparison: SMIRL against every other row", tables["paired"]) in md


def test_tables_print_each_fit_status_and_temperature(compared):
    md, result = compared
    rows = {r[0]: r for r in _rows(_section(md, "Table I (NID)"))}
    header = [c.strip() for c in _section(md, "Table I (NID)").split("\n\n")[1].splitlines()[0].strip("|").split("|")]
    fit, t_col = header.index("fit"), header.index("T (train)")
    assert rows["**Opt-IRL** (ours)"][fit] == "hit cap"   # Opt-IRL.max_iter=3: stopped before its criterion
    assert rows["**Uniform** (ours)"][fit] == "converged"
    assert rows["Closest (floor)"][fit] == "-" and rows["Closest (floor)"][t_col] == "-"
    study = result["studies"][0]
    assert study["fits"]["Opt-IRL"]["hit_cap"] and set(study["temperatures"]) == set(METHODS)
    # SMIRL's fit is the training sets' maximum likelihood up to its l1 term: its own scale is near T = 1
    assert 0.5 < study["temperatures"]["SMIRL"] < 2.0


def test_the_fitted_temperature_recovers_a_known_one():
    # demonstrations drawn by exp(R / T*) from their sets (demonstration included): the 1-D maximum likelihood
    # finds T* from the rewards alone
    import numpy as np
    from irl.evaluation.metrics import fit_temperature, log_likelihoods
    rng = np.random.default_rng(0)
    t_star, m, k = 0.3, 4000, 12
    r = rng.normal(size=(m, k + 1))
    p = np.exp(r / t_star)
    pick = np.array([rng.choice(k + 1, p=row / row.sum()) for row in p])
    r_demo = r[np.arange(m), pick]
    r_samples = np.stack([np.delete(row, j) for row, j in zip(r, pick)])
    t = fit_temperature(r_demo, r_samples)
    assert abs(t - t_star) < 0.03
    assert log_likelihoods(r_demo, r_samples, t).sum() >= log_likelihoods(r_demo, r_samples, 1.0).sum()
    # a reward scaled by 10 is the same model: its temperature scales with it
    assert fit_temperature(10 * r_demo, 10 * r_samples) == pytest.approx(10 * t, rel=1e-4)


def test_studies_side_by_side_compute_what_they_would_alone():
    # smirl compare runs its (seed, kind) studies in forked processes: the results must be this process's
    import numpy as np
    from dataclasses import replace
    from irl.data.demonstrations import load_demonstrations
    from irl.evaluation.experiments import ExperimentConfig, run_side_by_side
    from irl.learning.sample_features import RedistributionConfig
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO
    dset = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False)
    # (the baselines' own predictions would be most of the test's time; the compare above forks them)
    cfg = ExperimentConfig(methods=("SMIRL", "Uniform"), protocols=("station",),
                           redistribution=RedistributionConfig(n_samples=50))
    # the paper's split's first demonstrations, and its next ones (sampled once: the second run reads the cache)
    train, test = dset.split("train"), dset.split("test")
    jobs = [((dset.kind, SYNTHETIC_SCENARIO, train[i:i + 6], test[i // 2:i // 2 + 3], {}),
             {"config": replace(cfg, seed=seed), "progress": False, "log": lambda s: None})
            for seed, i in ((0, 0), (1, 6))]
    alone, forked = run_side_by_side(jobs, workers=1), run_side_by_side(jobs, workers=2)
    for a, f in zip(alone, forked):
        (a,), (f,) = a, f
        assert a.temperatures == f.temperatures and a.tempered_log_likelihood == f.tempered_log_likelihood
        for m in cfg.methods:
            np.testing.assert_array_equal(a.rewards[m].theta_array, f.rewards[m].theta_array)
            np.testing.assert_array_equal(a.seen[m].log_likelihood, f.seen[m].log_likelihood)
            np.testing.assert_array_equal(a.seen[m].med, f.seen[m].med)
    assert not np.array_equal(alone[0][0].rewards["SMIRL"].theta_array, alone[1][0].rewards["SMIRL"].theta_array)


def test_headline_gives_the_seen_med_over_the_seeds(compared):
    import numpy as np
    _, result = compared
    out = Path(result["figures"][0]).parent   # the result file is <out>.json beside the --out folder
    headline = json.loads((out.parent / f"{out.name}.json").read_text())["tables"]["headline"]
    assert headline["columns"][-2:] == ["MED ours, seeds 0, 1", "log-lik. ours, over the seeds"]
    row = next(r for r in headline["rows"] if r[0] == "SMIRL" and r[1] == "NID")
    per_seed = [st["seen"]["SMIRL"]["summary"]["med"]["mean"]
                for st in (result["studies"][0], result["other_seeds"]["1"][0])]
    mean, std = (float(x) for x in row[-2].split(" ± "))
    assert mean == pytest.approx(np.mean(per_seed), rel=2e-3) and std == pytest.approx(np.std(per_seed), rel=0.03)
    assert next(r for r in headline["rows"] if r[0] == "GCL")[-2:] == ["not run", "not run"]
