"""Learning rewards from roundabout demonstrations: SMIRL (sampling-based maximum-entropy IRL) and the seam
every IRL method plugs into.

Layers, bottom up: ``irl.data`` (demonstrations), ``irl.sampler`` (the SMIRL sampler), ``irl.model``
(rewards), ``irl.learning`` (the Trainer seam, SMIRL, the pipeline), ``irl.evaluation`` (metrics, the
study runner, tables, figures), ``irl.rl`` (learned rewards in Gymnasium), ``irl.commands`` / ``irl.cli``.

    from irl import load_demonstrations, learn_reward
    reward, history = learn_reward(load_demonstrations(root, scenario, "NID").split("train"))
"""
from irl.data.demonstrations import Demonstration, load_demonstrations
from irl.learning.pipeline import learn_reward
from irl.learning.smirl import SMIRL, SMIRLConfig   # importing it registers "SMIRL"
from irl.learning.null import Uniform, UniformConfig   # registers "Uniform", the null reward (no learning)
from irl.learning.trainer import (FitHistory, Reward, Trainer, TrainingData, available_methods, make_trainer,
                                  register_method)
from irl.model.reward import LinearReward, load_reward
from irl.sampler import SamplerConfig, sample, sample_split

__all__ = ["Demonstration", "FitHistory", "LinearReward", "Reward", "SMIRL", "SMIRLConfig", "SamplerConfig",
           "Trainer", "TrainingData", "Uniform", "UniformConfig", "available_methods", "learn_reward", "load_demonstrations", "load_reward",
           "make_trainer", "register_method", "sample", "sample_split"]
