"""The SMIRL pipeline on demonstrations: sample every demonstration (cached, in parallel), re-distribute,
fit. The fit itself is :class:`irl.learning.smirl.SMIRL` on a :class:`~irl.learning.trainer.TrainingData`."""
from __future__ import annotations

import time
from dataclasses import asdict
from typing import Mapping, Sequence

from irl.learning.sample_features import RedistributionConfig
from irl.learning.smirl import SMIRL, SMIRLConfig
from irl.learning.trainer import FitHistory, TrainingData
from irl.model.reward import LinearReward
from irl.sampler import SamplerConfig, sample_split


def learn_reward(demos: Sequence, names: Sequence[str] | None = None, sampler: SamplerConfig | None = None,
                 smirl: SMIRLConfig | None = None, redistribution: RedistributionConfig | None = None,
                 seed: int = 0, progress: bool = True, metadata: dict | None = None,
                 road_maps: Mapping | None = None) -> tuple[LinearReward, FitHistory]:
    """Sample, re-distribute and fit SMIRL on a list of demonstrations.

    Returns (LinearReward, FitHistory); the reward's metadata records the sampler and
    re-distribution settings and the sampling time.
    """
    sampler = sampler or SamplerConfig()
    redistribution = redistribution or RedistributionConfig()
    t0 = time.perf_counter()
    sets = sample_split(demos, sampler, seed=seed, progress=progress)
    t_sample = time.perf_counter() - t0
    meta = {"sampler_config_hash": sampler.hash, "seed": seed, "sampling_seconds": t_sample,
            "redistribution": asdict(redistribution), **(metadata or {})}
    data = TrainingData.of(demos, sets, names, redistribution, road_maps, seed=seed)
    return SMIRL(smirl).fit(data, metadata=meta)
