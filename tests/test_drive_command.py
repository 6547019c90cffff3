"""`smirl drive` end to end on the embedded synthetic roundabout, and its refusal of bad --policies entries."""
from __future__ import annotations

import json

import numpy as np
import pytest

from irl.cli import main
from irl.model.reward import LinearReward


def test_drive_on_the_embedded_data_end_to_end(tmp_path, capsys):
    rewards = tmp_path / "rewards"
    LinearReward(("a_lon", "j_lon", "a_lat", "v_des"), (1.0, 1.0, 1.0, 1.0), (1.0, 1.0, 1.0, 1.0)).save(
        rewards / "reward_NID_free_Uniform.json")
    out = tmp_path / "drive"
    code = main(["drive", "--policies", "log,idm,planner:Uniform", "--max-episodes", "1", "--windows", "--workers", "1",
                 "--rewards", str(rewards), "--out", str(out), "--quiet", "--result-name", "drive_test",
                 "--json-dir", str(tmp_path)])
    assert code == 0
    doc = json.loads((out / "drive.json").read_text())
    assert doc["policies"] == ["log", "idm", "planner:Uniform"]
    rows = {r["policy"]: r for r in doc["episodes"]}
    assert rows["log"]["ade"] < 0.2 and rows["log"]["reached_goal"]   # the human replayed is the human
    assert rows["idm"]["progress"] > 0   # the rule-based ego drives by the reactive agents' rules
    assert rows["planner:Uniform"]["decisions"] >= 1 and not rows["planner:Uniform"]["privileged"]
    assert (out / "drive.png").stat().st_size > 0 and "| planner:Uniform | 1 |" in (out / "drive.md").read_text()
    result = json.loads((tmp_path / "drive_test.json").read_text())
    assert [r[0] for r in result["tables"]["drive"]["rows"]] == ["log", "idm", "planner:Uniform"]
    ends = {r[0]: r for r in result["tables"]["terminations"]["rows"]}
    assert ends["log"][2] == "100.0"   # the human's own drive ends at its goal


@pytest.mark.parametrize("entry", ["planner:Nope", "ppo:", "ppo:/no/such/file.zip", "greedy", ""])
def test_bad_policies_entry_is_one_line_naming_it_and_the_allowed_forms(entry, capsys, tmp_path):
    code = main(["drive", "--policies", f"log,{entry}" if entry else "", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert (repr(entry) in err[0] or "no policy" in err[0]) and "planner:METHOD" in err[0] and "ppo:PATH" in err[0]


def test_gcl_policy_env_comes_through_the_method_seam():
    """`gcl-policy:PATH` drives in GCL's own set-up (continuous actions, its route inputs appended to the rows),
    reached through the registry's DrivesOwnPolicy capability, not by importing baselines from irl."""
    import gymnasium

    from irl.learning.trainer import make_trainer
    from irl.rl.drive import DrivesOwnPolicy
    trainer = make_trainer("GCL")
    assert isinstance(trainer, DrivesOwnPolicy)
    env = trainer.policy_env({"episodes": "NID"})
    plain = gymnasium.make("SMIRLRoundabout-v0", config={"episodes": "NID", "observation": {"route": False}})
    assert isinstance(env.action_space, gymnasium.spaces.Box) and env.action_space.shape == (2,)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (int(np.prod(plain.observation_space.shape)) + 6,) and np.isfinite(obs).all()


def test_longest_standstill_is_the_longest_stretch_below_the_standing_speed():
    from irl.rl.drive import longest_standstill
    x = np.r_[np.arange(10) * 0.5, np.full(15, 4.5), 4.5 + np.arange(1, 6) * 0.5, np.full(4, 7.0)]
    xy = np.c_[x, np.zeros_like(x)]
    assert longest_standstill(xy) == pytest.approx(1.5)   # 15 still frames; the last 4 (0.4 s) are shorter
    assert longest_standstill(xy[:10]) == 0.0 and longest_standstill(xy[:1]) == 0.0


def test_terminations_table_counts_how_each_policy_ended():
    from irl.rl.drive import terminations_table
    rows = [{"policy": "a", "termination": t, "longest_standstill_s": w}
            for t, w in [("goal", 0.0), ("horizon", 12.0), ("horizon", 3.0), ("collision", 20.0)]]
    tab = terminations_table(rows + [{"policy": "b", "termination": "offroad", "longest_standstill_s": 0.0}])
    a, b = tab["rows"]
    assert a == ["a", "4", "25.0", "50.0", "25.0", "0.0", "2", "1"]
    assert b == ["b", "1", "0.0", "0.0", "0.0", "100.0", "0", "0"]
