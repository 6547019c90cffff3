"""The SMIRL sampler: feasible spatiotemporal trajectory samples around each demonstration.

Three steps (paper, section II-B): paths by a discrete elastic band, pure-pursuit smoothing,
speed profiles around time-optimal suggestions with yield/pass decisions.

    from irl.sampler import SamplerConfig, sample, sample_split
    ss = sample(demo, SamplerConfig(), rng=0)          # SampleSet, xy (K, N, 2)
    sets = sample_split(demos, SamplerConfig(), seed=0)  # {key: SampleSet}, parallel and cached
"""
from irl.sampler.config import (CollisionConfig, InteractionConfig, PathConfig, SamplerConfig, SmoothingConfig,
                     SpeedConfig)
from irl.sampler.sampleset import SampleSet
from irl.sampler.steps import sample
from irl.sampler.split import cache_dir, demo_digest, sample_split

__all__ = ["SamplerConfig", "PathConfig", "SmoothingConfig", "SpeedConfig", "InteractionConfig",
           "CollisionConfig", "SampleSet", "sample", "sample_split", "cache_dir", "demo_digest"]
