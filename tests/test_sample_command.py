"""``smirl sample`` on the embedded synthetic roundabout, and the independent feasibility check."""
from __future__ import annotations

import json

import numpy as np
import pytest

from irl.cli import main


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("sample")
    rc = main(["sample", "--split", "test", "--limit", "2", "--workers", "1", "--quiet",
               "--json", str(out / "r.json"), "--plot", str(out / "f.png")])
    assert rc == 0
    return json.loads((out / "r.json").read_text()), out


def test_command_reports_quality_figures(report):
    r, out = report
    assert r["scenario"] == "SMIRL_Synthetic_Roundabout" and r["kind"] == "NID" and r["demos"] == 2
    assert 0 < r["coverage"]["med"]["mean"] < 0.3 and r["coverage"]["ade_m"]["max"] < 4.0
    f = r["feasibility"]
    assert f["share_start"] == 1.0 and f["share_collision_free"] == 1.0 and f["share_limits"] > 0.99
    assert r["diversity"]["share_inside"]["a_lat"] > 0 and set(r["diversity"]["features"]) >= {"a_lon", "v_des"}
    assert r["throughput"]["trajectories_per_s"] > 0
    assert (out / "f.png").stat().st_size > 50_000


def test_distinct_samples_follow_the_bin_quota_rule(report):
    """The paper's re-distribution gives every occupied bin a quota of floor or ceil(500 / B) draws, without
    replacement while the bin has members: a bin of n samples keeps min(quota, n) distinct ones. The expected
    count comes from the bin occupancy alone (cells counted here by hand from the sets' features), not from the
    re-distribution's draws."""
    from irl.data.demonstrations import load_demonstrations
    from irl.learning.redistribution import DEFAULT_BINS
    from irl.learning.sample_features import set_features
    from irl.sampler import sample_split
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root

    r, _ = report
    demos = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False).split("test")[:2]
    feats = set_features(demos, sample_split(demos, seed=0, progress=False))
    bounds = []
    for d in demos:
        f = feats[d.key]
        span = np.where(f.max(0) > f.min(0), f.max(0) - f.min(0), 1.0)
        cells = np.minimum(np.floor((f - f.min(0)) / span * DEFAULT_BINS), DEFAULT_BINS - 1)
        counts = np.unique(cells, axis=0, return_counts=True)[1]
        lo, hi = 500 // len(counts), -(-500 // len(counts))
        bounds.append((np.minimum(counts, lo).sum(), np.minimum(counts, hi).sum(), len(f)))
    got = r["redistribution"]["distinct_of_n_out"]
    # two demonstrations: min and max are their two counts, in some order
    pairs = [(got["min"], got["max"]), (got["max"], got["min"])]
    assert any(all(lo <= x <= hi for x, (lo, hi, _) in zip(pair, bounds)) for pair in pairs), (got, bounds)
    # the sets hold more than 500 samples, yet small bins are drawn with replacement: fewer than 500 distinct
    assert all(k > 500 for *_, k in bounds) and got["max"] < 500


def test_bad_input_is_one_line_error(capsys):
    assert main(["sample", "--samples", "0", "--quiet"]) == 2
    assert "--samples" in capsys.readouterr().err
    assert main(["sample", "--demo", "999/999999", "--quiet"]) == 2
    assert "999/999999" in capsys.readouterr().err


def test_feasibility_check_catches_collisions_and_limits():
    """The command's check is independent of the sampler's: it must flag hand-made violations."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from test_sampler import make_agents, make_demo

    from irl.sampler.feasibility import check_feasibility
    from irl.sampler import SamplerConfig, sample
    n = 80
    parked = np.tile([40.0, 0.0], (1, n, 1))
    demo = make_demo(n=n, v=5.0, agents=make_agents(parked, n=n))
    cfg = SamplerConfig(goal="free")   # the demonstration drives through the parked car: its goal is out of reach
    ss = sample(demo, cfg, rng=0)
    c = check_feasibility(demo, ss, cfg)
    assert c["start"].all() and c["limits"].all() and c["collision_free"].all()
    # drive straight through the parked car, and a 3 m/s jump in speed
    t = np.arange(n) * 0.1
    through = np.c_[demo.initial_state["xy"][0] + 5.0 * t, np.zeros(n)]
    jerky = through.copy()
    jerky[40:, 0] += np.cumsum(np.full(n - 40, 0.3))
    bad = ss.subset(np.zeros(2, int))
    bad = type(ss)(**{**bad.__dict__, "xy": np.stack([through, jerky])})
    c = check_feasibility(demo, bad, cfg)
    assert not c["collision_free"][0] and not c["limits"][1]
