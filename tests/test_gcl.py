"""GCL: the importance-sampled log partition function, the demonstrations' reconstructed actions, the
reward network's files, and a short run on the synthetic roundabout that moves the reward the right way."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from baselines.gcl import GCLConfig, cost_objective, effective_sample_size, log_partition, make_trainer
from baselines.gcl_policy import make_env_fn, predict, replay_demonstrations, warm_start
from baselines.gcl_reward import GCLReward
from roundabout_env.errors import DataError
from roundabout_env.features import FeatureContext


@pytest.fixture(scope="module")
def synthetic():
    from irl.data.demonstrations import load_demonstrations
    from roundabout_env.dataset import InteractionDataset
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    ds = InteractionDataset(default_root())
    dset = load_demonstrations(ds, SYNTHETIC_SCENARIO, kind="NID", progress=False)
    return dset.split("train"), ds.load_map(SYNTHETIC_SCENARIO), SYNTHETIC_SCENARIO


@pytest.mark.parametrize("sigma", [1.5, 3.0])
def test_log_partition_converges_to_the_true_value(sigma):
    # R(x) = -x^2 / 2 has Z = sqrt(2 pi); samples from q = N(0, sigma^2) estimate it by importance weights
    rng = np.random.default_rng(0)
    x = torch.as_tensor(rng.normal(0.0, sigma, 400_000))
    log_q = -0.5 * (x / sigma) ** 2 - math.log(sigma * math.sqrt(2 * math.pi))
    estimate = float(log_partition(-0.5 * x ** 2 - log_q))
    assert estimate == pytest.approx(0.5 * math.log(2 * math.pi), abs=0.01)


def test_effective_sample_size_and_objective():
    assert effective_sample_size(torch.zeros(50)) == pytest.approx(50.0)
    assert effective_sample_size(torch.tensor([0.0, -1e3, -1e3])) == pytest.approx(1.0)
    r_demo = torch.tensor([1.0, 2.0])
    r_bg = torch.tensor([1.0, 2.0, 0.0])
    # with log q = 0 the objective is mean R(demo) - log mean exp R(background)
    expected = 1.5 - math.log((math.e + math.e ** 2 + 1.0) / 3)
    assert float(cost_objective(r_demo, r_bg, torch.zeros(3))) == pytest.approx(expected)


def test_reconstructed_actions_replay_the_logged_trajectories(synthetic):
    demos, road_map, _ = synthetic
    demos = demos[:4]
    episodes = replay_demonstrations(demos, road_map, interactive=False)
    env = make_env_fn(demos, road_map, False, "sequential")()
    env.reset(seed=0)
    for ep, demo in zip(episodes, demos):
        assert np.abs(ep.actions).max() <= 1.0
        env.reset(options={"episode": ep.demo_index})
        for a in ep.actions:          # open loop: the actions alone, no tracking
            env.step(a)
        xy = np.asarray(env.unwrapped.ego_xy)
        assert len(xy) == len(ep.xy)
        ade = np.hypot(*(xy - demo.xy[: len(xy)]).T)[1:].mean()
        assert ade < 0.2
    env.close()


def test_reward_scores_saves_and_loads(synthetic, tmp_path):
    demos, _, _ = synthetic
    reward = GCLReward.create(False, (16,), seed=3, metadata={"method": "GCL"})
    ctx = FeatureContext.of(demos[0])
    xy = np.stack([demos[0].xy, demos[0].xy + 0.5])
    r = reward.score(xy, ctx)
    assert r.shape == (2,) and np.isfinite(r).all()
    path = reward.save(tmp_path / "gcl.json")
    again = GCLReward.load(path)
    np.testing.assert_allclose(again.score(xy, ctx), r)
    from irl.model.reward import load_reward
    np.testing.assert_allclose(load_reward(path).score(xy, ctx), r)
    assert again.names == reward.names == ("speed", "speed_gap", "a_lon", "a_lat")
    (tmp_path / "other.json").write_text('{"format_version": 1, "features": []}')
    with pytest.raises(DataError, match="other.json.*not a GCL reward"):
        GCLReward.load(tmp_path / "other.json")
    with pytest.raises(DataError, match="not found"):
        GCLReward.load(tmp_path / "missing.json")


def test_the_runner_scores_a_gcl_reward_on_the_shared_samples(synthetic):
    from irl.evaluation.experiments import score
    from irl.learning.sample_features import RedistributionConfig, sample_features
    from irl.sampler import SamplerConfig, sample_split
    from roundabout_env.features import NID_FEATURES
    demos = synthetic[0][:2]
    sf = sample_features(demos, sample_split(demos, SamplerConfig(), seed=0, progress=False), NID_FEATURES,
                         RedistributionConfig(n_samples=50))
    reward = GCLReward.create(False, (8,))
    ev = score(reward, sf, demos, "GCL")
    expected = reward.score(sf.xy_samples[0], FeatureContext.of(demos[0]))
    np.testing.assert_allclose(ev.rewards_samples[0, : len(expected)], expected)
    assert np.isfinite(ev.log_likelihood).all() and (ev.log_likelihood < 0).all()


def test_interactive_inputs_need_the_other_vehicle(synthetic):
    demos, _, _ = synthetic
    reward = GCLReward.create(True)
    with pytest.raises(ValueError, match="other_xy"):
        reward.score(demos[0].xy[None], FeatureContext(v_des=demos[0].v_des))


def test_config_overrides():
    assert make_trainer({"total_timesteps": 10, "hidden": [8]}).config.hidden == (8,)
    with pytest.raises(ValueError, match="unknown key 'budget'"):
        make_trainer({"budget": 1})
    with pytest.raises(ValueError, match="n_envs"):
        GCLConfig(n_envs=0)


def test_short_run_scores_demonstrations_above_the_initial_policy(synthetic):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv
    from irl.learning.sample_features import RedistributionConfig
    from irl.learning.trainer import TrainingData
    from irl.sampler import SamplerConfig, sample_split
    from roundabout_env.features import NID_FEATURES
    every, road_map, scenario = synthetic
    demos = [d for d in every if d.fold == "fit"][:6]
    val = [d for d in every if d.fold == "val"][:1]
    sets = sample_split(demos + val, SamplerConfig(), seed=0, progress=False)
    data = TrainingData(demos + val, sets, NID_FEATURES, np.ones(4), {scenario: road_map}, RedistributionConfig())
    cfg = {"total_timesteps": 1024, "n_envs": 1, "vec_env": "dummy", "n_steps": 512, "batch_size": 128,
           "bc_steps": 100, "dagger_rounds": 1, "cost_steps": 30, "hidden": (32, 32),
           "progress": False}
    trainer = make_trainer(cfg)
    reward, history = trainer.fit(data)
    assert history.iterations == 2 and len(history.curves["cost_loss"]) >= 1
    assert history.hit_cap and not history.converged   # two iterations: too few for the plateau criterion
    assert np.isfinite(history.curves["ess"]).all() and (history.curves["ess"] >= 1 - 1e-9).all()
    # the validation fold is held out of the fit and scored by the runner's metrics
    assert history.info["n_fit"] == len(demos) and history.info["validation_keys"] == [val[0].key]
    assert np.isfinite(history.curves["val_med"]).all() and np.isfinite(history.info["val_rollout_med"])
    assert trainer.uses_samples is False and trainer.warm_policy is not None

    # GCL's initial generator: a fresh Gaussian policy warm-started on the demonstrations as fit does
    initial = PPO("MlpPolicy", DummyVecEnv([make_env_fn(demos, road_map, False)]), seed=1, device="cpu",
                  policy_kwargs={"log_std_init": -2.0})
    warm_start(initial.policy, replay_demonstrations(demos, road_map, False), demos, road_map, False, 1, 100)
    rollouts = predict(initial, demos, road_map)
    contexts = [FeatureContext.of(d) for d in demos]
    untrained = GCLReward.create(False, (32, 32), seed=0)
    # the fit's initial network: same seed and sizes, the normalizer of the same demonstrations
    untrained.net.load_state_dict({**untrained.net.state_dict(), "mean": reward.net.mean, "std": reward.net.std})

    def gap(r):
        demo = np.array([r.score(d.xy[None], c)[0] for d, c in zip(demos, contexts)])
        roll = np.array([r.score(x[None], c)[0] for x, c in zip(rollouts, contexts)])
        return float(np.mean(demo - roll))
    # two iterations move the score towards the demonstrations, from an untrained network that scores the
    # initial policy's rollouts above them (since the wider off-road margins of the drive episodes, not yet
    # past 0); eight take it past 0
    assert gap(reward) > gap(untrained)
    longer, _ = make_trainer({**cfg, "total_timesteps": 4096}).fit(data)   # 8 iterations
    assert gap(longer) > 0
    xy = trainer.predict(reward, demos[:2])
    assert [p.shape for p in xy] == [d.xy.shape for d in demos[:2]]
    assert np.allclose(xy[0][0], demos[0].initial_state["xy"])


def test_a_fit_leaves_nothing_in_the_temp_directory(synthetic, tmp_path, monkeypatch):
    # SB3's default logger makes an SB3-<date> folder in tempfile.gettempdir() on every learn()
    import tempfile
    from irl.learning.sample_features import RedistributionConfig
    from irl.learning.trainer import TrainingData
    from irl.sampler import SamplerConfig, sample_split
    from roundabout_env.features import NID_FEATURES
    every, road_map, scenario = synthetic
    demos = every[:2]
    data = TrainingData(demos, sample_split(demos, SamplerConfig(), seed=0, progress=False), NID_FEATURES,
                        np.ones(4), {scenario: road_map}, RedistributionConfig(n_samples=20))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    # torch's own compile cache (torchinductor_<user>, once per machine, on its first import of _dynamo,
    # which torch.optim does lazily) is a cache, not a run's litter: created before the listing
    import torch._dynamo  # noqa: F401
    before = sorted(p.name for p in tmp_path.iterdir())
    trainer = make_trainer({"total_timesteps": 128, "n_envs": 1, "n_steps": 64, "batch_size": 32, "n_epochs": 1,
                            "bc_steps": 0, "cost_steps": 1, "hidden": (8,), "policy_hidden": (8,),
                            "validation": False, "progress": False})
    _, history = trainer.fit(data)
    assert history.info["timesteps"] == 128
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_the_study_seed_seeds_the_fit(synthetic):
    # --seeds k hands the fit TrainingData.seed = k: GCL's networks, PPO and envs must follow it
    from dataclasses import replace
    from irl.learning.sample_features import RedistributionConfig
    from irl.learning.trainer import TrainingData
    from irl.sampler import SamplerConfig, sample_split
    from roundabout_env.features import NID_FEATURES
    every, road_map, scenario = synthetic
    demos = every[:2]
    data = TrainingData(demos, sample_split(demos, SamplerConfig(), seed=0, progress=False), NID_FEATURES,
                        np.ones(4), {scenario: road_map}, RedistributionConfig(n_samples=20))
    tiny = {"total_timesteps": 64, "n_envs": 1, "n_steps": 64, "batch_size": 32, "n_epochs": 1, "bc_steps": 0,
            "cost_steps": 1, "hidden": (8,), "policy_hidden": (8,), "validation": False, "progress": False}

    def weights(seed):
        reward, _ = make_trainer(tiny).fit(replace(data, seed=seed))
        return torch.cat([p.detach().flatten() for p in reward.net.parameters()]), reward.metadata["config"]["seed"]
    (w0, s0), (w0_again, _), (w1, s1) = weights(0), weights(0), weights(1)
    assert (s0, s1) == (0, 1)
    assert torch.equal(w0, w0_again) and not torch.allclose(w0, w1)


def test_the_plateau_criterion_keeps_the_best_iteration():
    from baselines.gcl import _Best
    net, policy = torch.nn.Linear(2, 1), torch.nn.Linear(1, 1)
    best = _Best(patience=3, tol=0.01)
    kept = None
    for i, med in enumerate([1.0, 0.9, 0.899, 0.898, 0.95]):   # below 1 % better counts as flat
        with torch.no_grad():
            net.weight.fill_(float(i))
        best.update(med, i, net, policy)
        if i == 3:
            kept = net.weight.detach().clone()
        assert best.flat == (i == 4)
    assert best.index == 3 and best.med == 0.898
    best.restore(net, policy)
    assert torch.equal(net.weight, kept)
