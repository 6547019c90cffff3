"""The pipeline on the embedded synthetic roundabout: recovery of a known reward, the study runner, the CLI."""
import json
import subprocess
import sys

import numpy as np
import pytest

from irl.data.demonstrations import load_demonstrations
from irl.evaluation.experiments import ExperimentConfig, run_study
from irl.learning.recovery import recover
from irl.learning.sample_features import RedistributionConfig, sample_features
from irl.sampler import sample_split
from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root


@pytest.fixture(scope="module")
def nid_set():
    return load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False)


@pytest.fixture(scope="module")
def nid_features(nid_set):
    return sample_features(nid_set.demos, sample_split(nid_set.demos, progress=False))


def test_redistributed_sets_have_equal_size_and_the_demo_is_covered(nid_features):
    sf = nid_features
    assert sf.f_samples.shape == (len(sf), 500, 4) and sf.mask.all()
    # every demonstration lies inside the range of its samples for most features (samples on both sides)
    lo, hi = np.nanmin(sf.f_samples, 1), np.nanmax(sf.f_samples, 1)
    inside = ((sf.f_demo >= lo) & (sf.f_demo <= hi)).mean()
    assert inside > 0.8


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_known_reward_is_recovered(nid_features, seed):   # the paper protocol (goal-conditioned sets)
    out = recover(nid_features, [40.0, 10.0, 30.0, 60.0], n_demos=100, seed=seed)
    assert out["cosine"] >= 0.95
    assert 0.8 <= out["scale_ratio"] <= 1.2


def test_study_on_synthetic(nid_set):
    cfg = ExperimentConfig(redistribution=RedistributionConfig(n_samples=200))
    res = run_study("NID", SYNTHETIC_SCENARIO, nid_set.split("train"), nid_set.split("test"), {}, cfg,
                    progress=False, log=lambda s: None)
    ev = res.seen["SMIRL"]
    s = ev.summary()
    assert s["n_demonstrations"] == len(nid_set.split("test"))
    # the prediction is one of the samples: its MED is at least the closest sample's, and finite
    closest = np.array([np.sqrt(((x - xd[None]) ** 2).sum((1, 2))).min() / len(xd)   # the paper's MED
                        for x, xd in zip(res.test.xy_samples, res.test.xy_demo)])
    assert np.isfinite(ev.med).all() and (ev.med >= closest - 1e-9).all()
    # a log-likelihood within {demo} + its samples (its formula: test_metrics_of_a_hand_computed_case)
    assert (ev.log_likelihood < 0).all()
    # the learned reward explains the unseen test demonstrations better than no preference (uniform)
    assert ev.log_likelihood.mean() > -np.log(1 + res.test.mask.sum(1)).mean()
    assert set(res.redistribution) == {"with", "without"}
    reward = res.rewards["SMIRL"]
    theta, names = reward.theta_array, reward.names
    assert (theta >= 0).all() and theta.max() > 0
    assert all(theta[names.index(n)] == 0 for n in reward.metadata["active_bounds"])
    w = reward.normalized_weights()
    ref = "a_lon" if theta[names.index("a_lon")] > 0 else names[int(theta.argmax())]
    assert w[ref] == 1.0 and all(w[n] == pytest.approx(t / theta[names.index(ref)]) for n, t in zip(names, theta))
    d = res.to_dict()
    json.dumps(d, default=str)
    assert d["seen"]["SMIRL"]["summary"]["med"]["mean"] == pytest.approx(float(np.mean(ev.med)))


def test_metrics_of_a_hand_computed_case():
    """Two demonstrations, rewards chosen so that every figure is a small closed form. Demonstration 0 (reward 0)
    has samples of rewards 0 and log 3: p(demo) = 1 / (1 + 1 + 3), and its argmax is sample 1, 2 m off it at each
    of 4 steps: the paper's MED sqrt(4 * 2^2) / 4 = 1. Demonstration 1 (reward log 2) has one sample of reward
    log 2 and a masked slot whose reward (100) must not count: p = 2 / (2 + 2); its only sample is 1 m off at
    each step: MED sqrt(4) / 4 = 0.5."""
    from irl.evaluation.metrics import evaluate
    xy_demo = [np.zeros((4, 2)), np.zeros((4, 2))]
    off = lambda dy: np.c_[np.zeros(4), np.full(4, dy)]   # noqa: E731
    xy_samples = [np.stack([off(1.0), off(2.0)]), np.stack([off(1.0), off(5.0)])]
    ev = evaluate(None, xy_demo=xy_demo, xy_samples=xy_samples, mask=np.array([[True, True], [True, False]]),
                  rewards_demo=np.array([0.0, np.log(2)]),
                  rewards_samples=np.array([[0.0, np.log(3)], [np.log(2), 100.0]]), method="hand")
    assert ev.log_likelihood == pytest.approx([-np.log(5), -np.log(2)])
    assert ev.med == pytest.approx([1.0, 0.5])


def test_cli_errors_are_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "irl.cli", "data", "summary", "--data-root", str(tmp_path / "none")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "does not exist" in r.stderr


def test_cli_summary_json(tmp_path):
    out = tmp_path / "s.json"
    r = subprocess.run([sys.executable, "-m", "irl.cli", "data", "summary", "--quiet", "--json", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    sc = data["scenarios"][SYNTHETIC_SCENARIO]
    assert sc["NID"]["count"] >= 20 and sc["ID"]["count"] >= 20


def test_a_demonstration_without_samples_is_masked(nid_set):
    from irl.sampler import SampleSet
    demos = nid_set.demos[:3]
    sets = sample_split(demos, progress=False)
    ss = sets[demos[0].key]
    sets[demos[0].key] = ss.subset(np.zeros(0, int))
    sf = sample_features(demos, sets, redistribution=RedistributionConfig(n_samples=50))
    assert not sf.mask[0].any() and sf.mask[1:].all()
    assert isinstance(ss, SampleSet)


def test_seeds_table_is_the_mean_and_std_over_seeds(nid_set):
    from irl.evaluation.tables import seeds_table
    train, test = nid_set.split("train")[:6], nid_set.split("test")[:3]
    runs = {seed: [run_study("NID", SYNTHETIC_SCENARIO, train, test, {}, ExperimentConfig(seed=seed), progress=False,
                             log=lambda s: None)] for seed in (0, 1)}
    text = seeds_table(runs)
    meds = [runs[seed][0].seen["SMIRL"].summary()["med"]["mean"] for seed in (0, 1)]
    assert meds[0] != meds[1]   # the seed changes the samples
    assert f"| {runs[0][0].label} | SMIRL | {SYNTHETIC_SCENARIO} test | {np.mean(meds):.3g} ± {np.std(meds):.2g} |" in text


def test_seeds_option_refuses_bad_lists(capsys):
    from irl.cli import main
    assert main(["compare", "--seeds", "0,x", "--quiet"]) == 2
    assert capsys.readouterr().err.strip() == "smirl: error: --seeds '0,x': expected comma-separated integers, e.g. 0,1,2"
