"""Demonstrations and their sample sets as the (M, K, F) feature arrays every method trains and is scored on.

One place computes the features of demonstrations and samples (through
:mod:`irl.features`, so both go through the same code) and applies the
re-distribution, so that SMIRL, the baselines and the metrics all see the same
samples.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from .features import ID_FEATURES, NID_FEATURES, FeatureConfig, FeatureContext, feature_array
from .redistribution import redistribute


@dataclass(frozen=True)
class RedistributionConfig:
    """How each sample set is brought to ``n_samples``.

    mode "bins": the paper's uniform bins in feature space, each occupied bin resampled to about the
    same count; "random": a uniform random subset of the same size (the paper's "without re-distribution",
    at equal set size); "none": every sample kept (padded and masked).
    """

    mode: str = "bins"
    n_samples: int = 500
    bins: int = 4
    seed: int = 0

    def __post_init__(self):
        if self.mode not in ("bins", "random", "none"):
            raise ValueError(f"re-distribution mode must be 'bins', 'random' or 'none', got {self.mode!r}")
        if self.n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {self.n_samples}")


def default_names(demos) -> tuple[str, ...]:
    """The paper's feature set: four for NID, six when the demonstrations interact."""
    return ID_FEATURES if all(d.interaction is not None for d in demos) else NID_FEATURES


@dataclass(frozen=True, eq=False)
class SampleFeatures:
    """Features of M demonstrations and their (re-distributed) samples."""

    keys: list[str]
    names: tuple[str, ...]
    f_demo: np.ndarray                 # (M, F) raw features
    f_samples: np.ndarray              # (M, K, F) raw features, NaN where masked
    mask: np.ndarray                   # (M, K) True for a real sample
    xy_demo: list[np.ndarray]          # M arrays (N_i, 2)
    xy_samples: list[np.ndarray]       # M arrays (K, N_i, 2), row m matching f_samples[i, m]
    decision: list[np.ndarray] = field(default_factory=list)  # M arrays (K,) of "free"/"yield"/"pass"

    def __len__(self) -> int:
        return len(self.keys)


def sample_features(demos, sample_sets: dict, names=None, redistribution: RedistributionConfig = RedistributionConfig(),
                    feature_config: FeatureConfig = FeatureConfig()) -> SampleFeatures:
    """Compute features of ``demos`` and their sample sets (``{key: SampleSet}``), then re-distribute."""
    names = tuple(names or default_names(demos))
    rc = redistribution
    f_demo, f_s, xy_s, dec = [], [], [], []
    for d in demos:
        ss = sample_sets[d.key]
        ctx = FeatureContext.of(d)
        f_demo.append(feature_array(d.xy, ctx, names, feature_config))
        fk = feature_array(ss.xy, ctx, names, feature_config)
        rng = np.random.default_rng([rc.seed, zlib.crc32(d.key.encode())])
        if rc.mode == "bins":
            idx = redistribute(fk, rc.n_samples, rng, bins=rc.bins)
        elif rc.mode == "random":
            idx = np.sort(rng.choice(len(fk), min(rc.n_samples, len(fk)), replace=False))
        else:
            idx = np.arange(len(fk))
        f_s.append(fk[idx])
        xy_s.append(ss.xy[idx])
        dec.append(np.asarray(ss.decision)[idx])
    K = max(len(f) for f in f_s)
    F = len(names)
    f_samples = np.full((len(demos), K, F), np.nan)
    mask = np.zeros((len(demos), K), bool)
    for i, f in enumerate(f_s):
        f_samples[i, :len(f)] = f
        mask[i, :len(f)] = True
    return SampleFeatures([d.key for d in demos], names, np.stack(f_demo), f_samples, mask,
                          [np.asarray(d.xy) for d in demos], xy_s, dec)
