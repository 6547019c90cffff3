"""A method defined outside the package plugs into `smirl compare` through the registry alone."""
import json

import numpy as np
import pytest
from PIL import Image

import irl
from irl.cli import main
from irl.learning.smirl import SMIRLConfig
from irl.learning.trainer import FitHistory, TrainingData, register_method
from irl.model.reward import LinearReward, load_reward
from roundabout_env.synthetic import default_root


class ToyTrainer:
    """A random linear reward over the data's features, with one made-up learning curve."""

    def __init__(self, overrides=None):
        self.shift = int((overrides or {}).get("shift", 0))

    def fit(self, data: TrainingData):
        rng = np.random.default_rng(data.seed + self.shift)
        theta = rng.uniform(0.1, 1.0, len(data.names))
        reward = LinearReward(data.names, theta, data.scales, {"method": "Toy", "roads": sorted(data.road_maps)})
        curve = np.cumsum(rng.uniform(size=6))
        return reward, FitHistory(curves={"toy_loss": curve}, iterations=5, wall_time=0.0, converged=True)


register_method("Toy", ToyTrainer)


def _compare(tmp_path, methods, *extra):
    out = tmp_path / methods.replace(",", "_")
    code = main(["compare", "--data-root", str(default_root()), "--kinds", "NID", "--methods", methods, "--quiet",
                 "--out", str(out), "--set", "redistribution.n_samples=100", *extra])
    assert code == 0
    return out, json.loads((out / "results.json").read_text())


def _sections(md: str) -> dict[str, str]:
    parts = md.split("\n\n**")
    return {p.split(":")[0].strip("*"): p for p in parts if p.strip()}


def test_a_toy_method_appears_in_every_table_and_figure(tmp_path):
    out, result = _compare(tmp_path, "SMIRL,Toy")
    sections = _sections((out / "tables.md").read_text())
    for title, text in sections.items():
        if "re-distribution" in text.split("\n")[0] and "VI" in title:
            continue   # the ablation of SMIRL alone
        if title.startswith("Not evaluated"):
            continue
        assert "Toy" in text, f"Toy missing from {title}"
    assert any("VI" in t for t in sections)     # SMIRL was among the methods: the ablation ran
    for path in result["figures"]:
        legend = Image.open(path).text["Legend"]
        assert "Toy" in legend and "SMIRL" in legend, (path, legend)
    study = result["studies"][0]
    assert set(study["rewards"]) == {"SMIRL", "Toy"}
    reward = load_reward(study["reward_files"]["Toy"])
    assert isinstance(reward, LinearReward) and reward.metadata["roads"]   # the road maps reached the method
    assert study["fits"]["Toy"]["curves"]["toy_loss"]
    # every reward file records the hyperparameters it was fitted with (SMIRL's are a dataclass; Toy's are not)
    smirl = load_reward(study["reward_files"]["SMIRL"]).metadata
    assert smirl["hyperparameters"]["l1"] == SMIRLConfig().l1 and "bench_tuning" in smirl["tuned_by"]
    assert "hyperparameters" not in reward.metadata


def test_a_run_with_only_another_method_works_and_takes_its_overrides(tmp_path):
    out, result = _compare(tmp_path, "Toy", "--set", "Toy.shift=3")
    md = (out / "tables.md").read_text()
    assert "SMIRL (ours)" not in md and "Table VI" not in md
    assert result["config"]["method_configs"] == {"Toy": {"shift": 3}}
    theta = load_reward(out / "reward_NID_station_Toy.json").theta_array
    np.testing.assert_array_equal(theta, np.random.default_rng(3).uniform(0.1, 1.0, 4))   # seed 0 + shift 3


def test_set_rejects_an_unknown_field_in_one_line(tmp_path, capsys):
    code = main(["compare", "--data-root", str(default_root()), "--methods", "SMIRL", "--quiet", "--out",
                 str(tmp_path), "--set", "sampler.speed.no_such_field=4"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "no_such_field" in err and "\n" not in err


def test_set_parses_to_the_field_type():
    from argparse import Namespace
    from irl.commands import config_overrides
    over = config_overrides(Namespace(set=["sampler.speed.n_local=4", "SMIRL.l1=0.5",
                                           "redistribution.mode=random"]), ("SMIRL",))
    assert over["sampler"].speed.n_local == 4 and over["redistribution"].mode == "random"
    assert irl.make_trainer("SMIRL", over["methods"]["SMIRL"]).config.l1 == 0.5
    with pytest.raises(ValueError, match="n_local"):
        config_overrides(Namespace(set=["sampler.speed.n_local=many"]))


def test_unseen_split_test_scores_the_unseen_roundabouts_test_splits_and_says_so(tmp_path):
    from irl.data.demonstrations import load_demonstrations
    from roundabout_env.synthetic import UNSEEN_SCENARIO
    out, result = _compare(tmp_path, "Toy", "--protocols", "free", "--unseen-split", "test",
                           "--unseen", UNSEEN_SCENARIO)
    test = load_demonstrations(default_root(), UNSEEN_SCENARIO, "NID", progress=False).split("test")
    study = result["studies"][0]
    assert result["config"]["unseen_split"] == "test"
    assert study["counts"][f"unseen:{UNSEEN_SCENARIO}"] == len(test) > 0
    md = (out / "tables.md").read_text()
    assert f"{UNSEEN_SCENARIO} test ({len(test)})" in md and "their test split only" in md


def test_unseen_split_is_refused_with_all_files(capsys):
    code = main(["compare", "--data-root", str(default_root()), "--all-files", "--unseen-split", "test", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "--unseen-split" in err and "\n" not in err
