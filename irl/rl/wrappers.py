"""Learned rewards inside Gymnasium and stable-baselines3 environments.

- :class:`LearnedRewardWrapper` replaces an env's reward by a learned linear reward
  (e.g. :class:`irl.model.reward.LinearReward`) applied to the per-step feature terms,
  on SMIRLRoundabout-v0 (which reports them in ``info["features"]``) or on any
  highway-env env (the wrapper computes them from the ego's positions), so a
  reward learned on recordings transfers to another simulator.
- :class:`RewardNetWrapper` does the same for a ``torch.nn.Module`` reward net
  ``net(obs, act, next_obs, done)``.
- :class:`RewardVecEnvWrapper` is the vector-env form for stable-baselines3, in the
  spirit of imitation's: ``reward_fn(obs, act, next_obs, done) -> (n_envs,)``.

All keep the environment's own reward in ``info["env_reward"]``. The per-step
terms are those of :func:`roundabout_env.features.window_step_terms` (the last 2 s of the
driven trajectory, causal), the same function the environment reports in ``info["features"]``; their mean over an episode is the trajectory's
feature vector, so the summed per-step reward is N times R(xi) up to the
smoothing at the window's edge.
"""
from __future__ import annotations

from typing import Callable, Sequence

import gymnasium as gym
import numpy as np

from roundabout_env.features import FEATURE_WINDOW, INTERACTION_FEATURES, FeatureContext, window_step_terms

# reward of a batch of transitions: (obs, act, next_obs, done) -> (n,), imitation's interface
TransitionRewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _ego(env: gym.Env):
    u = env.unwrapped
    vehicle = getattr(u, "vehicle", None)
    if vehicle is None:
        raise TypeError(f"{type(u).__name__} has no ego vehicle (.vehicle): not a highway-env environment")
    return vehicle


class TrajectoryFeatures:
    """Per-step feature terms of the ego's driven trajectory in any highway-env env (10 Hz policy steps)."""

    def __init__(self, names: Sequence[str], v_des: float | None = None, window: int = FEATURE_WINDOW):
        bad = [n for n in names if n in INTERACTION_FEATURES]
        if bad:
            raise ValueError(f"features {bad} need the interacting vehicle of a demonstration; outside "
                             "SMIRLRoundabout-v0 only non-interactive features can be computed")
        self.names = tuple(names)
        self.v_des = v_des
        self.window = window
        self.xy: list[np.ndarray] = []

    def reset(self, env: gym.Env) -> None:
        u = env.unwrapped
        cfg = getattr(u, "config", {})
        if isinstance(cfg, dict) and cfg.get("policy_frequency", 10) != 10:
            raise ValueError(f"feature terms are defined on the 0.1 s grid: {type(u).__name__} runs at "
                             f"policy_frequency={cfg['policy_frequency']} Hz; configure it to 10")
        self.xy = [np.array(_ego(env).position, float)]

    def __call__(self, env: gym.Env) -> np.ndarray:
        ego = _ego(env)
        self.xy.append(np.array(ego.position, float))
        v_des = self.v_des
        if v_des is None:
            lane = getattr(ego, "lane", None)
            v_des = getattr(lane, "speed_limit", None) or getattr(env.unwrapped, "demonstration", None).v_des
        return window_step_terms(self.xy, FeatureContext(v_des=float(v_des)), self.names, window=self.window)


class LearnedRewardWrapper(gym.Wrapper):
    """Replace the reward by ``reward(features)``, the learned reward of this step's feature terms.

    ``reward`` is any callable on raw ``(..., F)`` feature arrays with ``.names`` (a LinearReward:
    ``-theta^T (f / scale)``). Features come from ``info["features"]`` when the env reports them
    (SMIRLRoundabout-v0), otherwise from ``features_fn(env) -> (F,)`` (default: the ego's trajectory
    through :mod:`roundabout_env.features`). ``info["env_reward"]`` keeps the original, ``info["learned_features"]``
    the vector used.
    """

    def __init__(self, env: gym.Env, reward, features_fn: Callable[[gym.Env], np.ndarray] | None = None,
                 v_des: float | None = None):
        super().__init__(env)
        self.reward = reward
        self.names = tuple(reward.names)
        self._own = features_fn is None
        self.features_fn = features_fn or TrajectoryFeatures(self.names, v_des)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if self._own:
            self.features_fn.reset(self.env)
        return obs, info

    def _features(self, info: dict) -> np.ndarray:
        reported = info.get("features")
        if isinstance(reported, dict) and all(n in reported for n in self.names):
            if self._own:
                self.features_fn.xy.append(np.array(_ego(self.env).position, float))
            return np.array([reported[n] for n in self.names], float)
        return np.asarray(self.features_fn(self.env), float)

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        f = self._features(info)
        info = dict(info, env_reward=env_reward, learned_features=f)
        return obs, float(np.asarray(self.reward(f)).reshape(())), terminated, truncated, info


class RewardNetWrapper(gym.Wrapper):
    """Replace the reward by a torch reward net ``net(obs, act, next_obs, done) -> (1,)`` (batched inputs)."""

    def __init__(self, env: gym.Env, net, device: str = "cpu"):
        super().__init__(env)
        self.fn = reward_net_fn(net, device)
        self._obs = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        r = self.fn(np.asarray(self._obs)[None], np.asarray(action)[None], np.asarray(obs)[None],
                    np.array([terminated or truncated]))
        self._obs = obs
        return obs, float(r[0]), terminated, truncated, dict(info, env_reward=env_reward)


def reward_net_fn(net, device: str = "cpu") -> TransitionRewardFn:
    """A ``reward_fn(obs, act, next_obs, done)`` from a torch module taking float tensors of the same order."""
    import torch

    def fn(obs, act, next_obs, done):
        with torch.no_grad():
            t = [torch.as_tensor(np.asarray(x, np.float32), device=device) for x in (obs, act, next_obs, done)]
            return net(*t).reshape(len(obs)).cpu().numpy().astype(np.float64)
    return fn


def _vec_env_wrapper_base():
    from stable_baselines3.common.vec_env import VecEnvWrapper
    return VecEnvWrapper


class RewardVecEnvWrapper(_vec_env_wrapper_base()):
    """stable-baselines3 VecEnv whose rewards are ``reward_fn(obs, act, next_obs, done)`` (imitation's
    interface). ``next_obs`` of an env that just finished is its terminal observation (SB3 already reset it);
    the original rewards are in ``info["env_reward"]``."""

    def __init__(self, venv, reward_fn: TransitionRewardFn):
        super().__init__(venv)
        self.reward_fn = reward_fn
        self._obs = None
        self._actions = None

    def reset(self):
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rews, dones, infos = self.venv.step_wait()
        next_obs = np.array(obs, copy=True)
        for i, done in enumerate(dones):
            if done and "terminal_observation" in infos[i]:
                next_obs[i] = infos[i]["terminal_observation"]
        new = np.asarray(self.reward_fn(self._obs, self._actions, next_obs, dones), dtype=np.float32)
        if new.shape != rews.shape:
            raise ValueError(f"reward_fn returned shape {new.shape}, expected {rews.shape}")
        for i, r in enumerate(rews):
            infos[i]["env_reward"] = float(r)
        self._obs = obs
        return obs, new, dones, infos
