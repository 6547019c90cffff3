"""The null reward "Uniform": theta = 1 on every scaled feature, no fit. A real method through the seam (so it
is scored on the likelihood like any other), it is what every learned reward's lift is measured against: a
method that does not beat it has learned nothing the tables can see.

The set-based nulls that are not rewards, "Random" (the expectation of a uniformly random sample of each set)
and "Closest" (the set's sample nearest the demonstration, the floor of MED), are in
:mod:`irl.evaluation.nulls`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from irl.learning.trainer import FitHistory, TrainingData, register_method
from irl.model.reward import LinearReward, make_metadata
from roundabout_env.configs import merge_config

UNIFORM = "Uniform"


@dataclass(frozen=True)
class UniformConfig:
    """The weight every scaled feature gets (1: each feature counts as much as its training maximum)."""

    weight: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.weight) and self.weight > 0):
            raise ValueError(f"weight must be a finite positive number, got {self.weight!r}")


class Uniform:
    """R = -weight * sum_j f_j / scale_j over the data's features and scales; reads no samples, so its one
    fit per kind is scored under every protocol."""

    uses_samples = False

    def __init__(self, config: UniformConfig = UniformConfig()):
        self.config = config

    def fit(self, data: TrainingData) -> tuple[LinearReward, FitHistory]:
        theta = np.full(len(data.names), self.config.weight)
        meta = make_metadata(UNIFORM, config={"weight": self.config.weight}, n_demonstrations=len(data.demonstrations),
                             note="no learning: the same weight on every scaled feature")
        reward = LinearReward(names=data.names, theta=theta, scales=data.scales, metadata=meta)
        history = FitHistory(curves={}, iterations=0, wall_time=0.0, converged=True, message="no fit")
        return reward, history


def make_uniform(overrides: Mapping[str, Any] | None = None) -> Uniform:
    """The registered factory (``--methods Uniform``), with :class:`UniformConfig` fields overridden by name."""
    return Uniform(merge_config(UniformConfig(), overrides, UNIFORM))


register_method(UNIFORM, make_uniform)
