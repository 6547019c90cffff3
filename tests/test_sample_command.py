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
    assert 1 <= r["redistribution"]["distinct_of_n_out"]["min"] <= 500
    assert r["throughput"]["trajectories_per_s"] > 0
    assert (out / "f.png").stat().st_size > 50_000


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
    ss = sample(demo, SamplerConfig(), rng=0)
    c = check_feasibility(demo, ss, SamplerConfig())
    assert c["start"].all() and c["limits"].all() and c["collision_free"].all()
    # drive straight through the parked car, and a 3 m/s jump in speed
    t = np.arange(n) * 0.1
    through = np.c_[demo.initial_state["xy"][0] + 5.0 * t, np.zeros(n)]
    jerky = through.copy()
    jerky[40:, 0] += np.cumsum(np.full(n - 40, 0.3))
    bad = ss.subset(np.zeros(2, int))
    bad = type(ss)(**{**bad.__dict__, "xy": np.stack([through, jerky])})
    c = check_feasibility(demo, bad, SamplerConfig())
    assert not c["collision_free"][0] and not c["limits"][1]
