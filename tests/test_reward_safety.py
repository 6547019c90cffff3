"""Learned-reward wrappers keep the env's safety terms: a crash never pays, whatever the learned reward."""
from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import numpy as np
import pytest
import torch

from irl.model.reward import LinearReward
from irl.rl.wrappers import SAFETY_WEIGHTS, LearnedRewardWrapper, RewardNetWrapper, RewardVecEnvWrapper, SafetyTerms
from test_env import toy_env

# a learned reward whose returns reach thousands per episode: it punishes every step off the speed limit,
# so ending the episode early pays
HEAVY = LinearReward(("v_des",), (50.0,), (1.0,))


def _episode(env, crash: bool) -> tuple[float, dict]:
    """Return and last info of one episode: the ego follows its log, or accelerates flat out into the car
    12 m ahead of it on the straight entry."""
    env.reset(seed=0)
    u = env.unwrapped
    total = 0.0
    while True:
        action = np.array([1.0, 0.0], np.float32) if crash else u.log_action()
        _, r, term, trunc, info = env.step(action)
        total += r
        if term or trunc:
            return total, info


def test_crashing_scores_below_finishing_with_the_safety_terms():
    env = LearnedRewardWrapper(toy_env(config={"horizon": 80}), HEAVY)
    crash, info = _episode(env, crash=True)
    assert info["termination"] == "collision"
    finish, info = _episode(env, crash=False)
    assert info["termination"] in ("horizon", "goal") and finish < -1000   # the learned return is in the thousands
    assert crash < finish
    # without them, the crash pays: the problem the safety terms solve
    bare = LearnedRewardWrapper(toy_env(config={"horizon": 80}), HEAVY, safety=False)
    assert _episode(bare, crash=True)[0] > _episode(bare, crash=False)[0]


def test_the_bound_holds_for_any_learned_rewards_in_range():
    lo, hi = -7.0, 3.0
    terms = SafetyTerms((lo, hi))
    for horizon in (1, 10, 300):
        for t in (1, horizon // 2 + 1, horizon):
            # the best a crash at step t can do: the best learned reward every step, the whole route's progress
            steps = [hi + terms({"rewards": {"progress": 1.0 / t, "collision": 0.0, "offroad": 0.0}, "horizon": horizon})
                     for _ in range(t - 1)]
            steps.append(hi + terms({"rewards": {"progress": 1.0 / t, "collision": 1.0, "offroad": 0.0},
                                     "horizon": horizon}))
            # the worst finishing can do: the worst learned reward every step and no progress
            assert sum(steps) < horizon * lo, (horizon, t)


def test_net_and_vec_env_wrappers_add_the_terms():
    class Net(torch.nn.Module):
        def forward(self, obs, act, next_obs, done):
            return torch.full((len(obs), 1), -100.0)   # beyond the range: clipped to -5

    env = RewardNetWrapper(toy_env(config={"horizon": 40}), Net(), reward_range=(-5.0, 0.0))
    env.reset(seed=0)
    u = env.unwrapped
    u.vehicle.position = u.road.vehicles[1].position.copy()
    _, r, term, _, info = env.step(u.log_action())
    unit = (u.horizon + 1) * 5.0
    expected = unit * (SAFETY_WEIGHTS["collision"] + SAFETY_WEIGHTS["progress"] * info["rewards"]["progress"])
    assert term and info["learned_reward"] == -5.0
    assert info["safety_reward"] == pytest.approx(expected) and r == pytest.approx(-5.0 + expected)

    from stable_baselines3.common.vec_env import DummyVecEnv

    def reward_fn(obs, act, next_obs, done):
        return np.full(len(obs), -1.0)

    reward_fn.reward_range = (-1.0, 0.0)   # the bound a reward function may carry itself
    venv = RewardVecEnvWrapper(DummyVecEnv([lambda: toy_env(config={"horizon": 40})] * 2), reward_fn)
    venv.reset()
    _, rews, _, infos = venv.step(np.zeros((2, 2), np.float32))
    for r, info in zip(rews, infos):
        assert info["learned_reward"] == -1.0
        assert r == pytest.approx(-1.0 + info["safety_reward"], rel=1e-6)
        assert info["safety_reward"] == pytest.approx(41.0 * SAFETY_WEIGHTS["progress"] * info["rewards"]["progress"],
                                                      rel=1e-6)


def test_bad_safety_settings_are_refused():
    with pytest.raises(ValueError, match="would let a crash pay"):
        SafetyTerms((-1.0, 0.0), {"collision": -1.0})
    with pytest.raises(ValueError, match="unknown terms"):
        SafetyTerms((-1.0, 0.0), {"speed": -1.0})
    with pytest.raises(ValueError, match="reward_range must be finite"):
        SafetyTerms((0.0, -1.0))
    with pytest.raises(ValueError, match="need the episode's horizon"):
        SafetyTerms((-1.0, 0.0))({"rewards": {"collision": 1.0}})
