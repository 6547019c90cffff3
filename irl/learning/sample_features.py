"""Demonstrations and their sample sets as the (M, K, F) feature arrays every method trains and is scored on.

One place computes the features of demonstrations and samples (through
:mod:`roundabout_env.features`, so both go through the same code) and applies the
re-distribution, so that SMIRL, the baselines and the metrics all see the same
samples.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from roundabout_env.features import ID_FEATURES, NID_FEATURES, FeatureConfig, FeatureContext, feature_array
from irl.executor import one_thread
from irl.learning.redistribution import DEFAULT_BINS, redistribute_sets
from irl.sampler.split import demo_seed


@dataclass(frozen=True)
class RedistributionConfig:
    """How each sample set is brought to ``n_samples``.

    mode "bins": the paper's uniform bins in feature space, each occupied bin resampled to about the
    same count; "random": a uniform random subset of the same size (the paper's "without re-distribution",
    at equal set size); "density": drawn with probability 1 / rho(f), rho a Gaussian kernel density of the
    normalised features (the principled alternative to bins); "none": every sample kept (padded and masked).
    """

    mode: str = "bins"
    n_samples: int = 500
    bins: int = DEFAULT_BINS
    seed: int = 0

    def __post_init__(self):
        if self.mode not in ("bins", "density", "random", "none"):
            raise ValueError(f"re-distribution mode must be 'bins', 'density', 'random' or 'none', got {self.mode!r}")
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
    xy_samples: Sequence[np.ndarray]   # M arrays (K, N_i, 2), row m matching f_samples[i, m]
    decision: list[np.ndarray] = field(default_factory=list)  # M arrays (K,) of "free"/"yield"/"pass"

    def __len__(self) -> int:
        return len(self.keys)


class PickedPositions(Sequence):
    """The positions of each demonstration's picked samples, computed when first read (a SMIRL fit reads none;
    scores and figures read those of the test sets), once."""

    def __init__(self, sets: list, picks: list[np.ndarray]):
        self._sets, self._picks, self._done = sets, picks, {}

    def __len__(self) -> int:
        return len(self._sets)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        i = range(len(self))[i]   # negative and out-of-range indices as a list has them
        if i not in self._done:   # the set is let go once its rows are computed (a study keeps these, not the sets)
            self._done[i] = self._sets[i].positions(self._picks[i])
            self._sets[i] = None
        return self._done[i]


def memory_estimate(demos, n_samples: int, n_features: int) -> int:
    """Bytes the re-distributed sets of ``demos`` take: positions (K, N, 2), features and indices."""
    frames = sum(int(d.n) for d in demos)
    return int(n_samples) * (frames * 2 * 8 + len(demos) * (n_features + 2) * 8)


def check_memory(demos, n_samples: int, n_features: int) -> None:
    """Refuse a sample count whose arrays cannot fit in the memory available (before any work)."""
    need = memory_estimate(demos, n_samples, n_features)
    try:
        free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):   # not a POSIX system: no estimate of the free memory
        return
    if need > 0.8 * free:
        raise ValueError(f"{n_samples} samples for each of {len(demos)} demonstrations need about "
                         f"{need / 1e9:.3g} GB, more than the {free / 1e9:.3g} GB of memory available")


def set_features(demos, sample_sets: dict, names=None, feature_config: FeatureConfig = FeatureConfig()
                 ) -> dict[str, np.ndarray]:
    """Features (K, F) of every demonstration's samples, by key (names: the paper's set for the kind)."""
    out = {}
    with one_thread():   # small arrays: extra threads only contend (8x slower under load)
        for d in demos:
            if d.key not in sample_sets:
                raise ValueError(f"no sample set for demonstration {d.key}")
            ss = sample_sets[d.key]
            # remembered on the sample set (it belongs to this demonstration), so that several fits and
            # evaluations on the same samples compute their features once
            chosen = tuple(names or default_names([d]))
            out[d.key] = ss.features(chosen, feature_config, lambda: feature_array(
                ss.positions(), FeatureContext.of(d), chosen, feature_config))
    return out


def remember_features(demo, sample_set, names, feature_config: FeatureConfig = FeatureConfig()) -> None:
    """The features of one set, remembered on it (for :func:`irl.sampler.sample_split`'s ``prepare``: the
    sampling workers compute them in parallel, and :func:`set_features` then finds them)."""
    set_features([demo], {demo.key: sample_set}, names, feature_config)


def demo_features(demos, names, feature_config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """(M, F) features of the demonstrations themselves."""
    return np.stack([feature_array(d.xy, FeatureContext.of(d), tuple(names), feature_config) for d in demos])


def sample_features(demos, sample_sets: dict, names=None, redistribution: RedistributionConfig = RedistributionConfig(),
                    feature_config: FeatureConfig = FeatureConfig()) -> SampleFeatures:
    """Compute features of ``demos`` and their sample sets (``{key: SampleSet}``), then re-distribute."""
    names = tuple(names or default_names(demos))
    rc = redistribution
    check_memory(demos, rc.n_samples, len(names))
    feats = set_features(demos, sample_sets, names, feature_config)
    empty = [d for d in demos if len(feats[d.key]) == 0]   # the sampler found no feasible alternative
    if rc.mode in ("bins", "density"):
        picks = redistribute_sets([d for d in demos if len(feats[d.key])], feats, rc.n_samples, rc.bins, rc.seed,
                                  rc.mode)
        picks.update({d.key: np.zeros(0, int) for d in empty})
    else:
        picks = {}
        for d in demos:
            k = len(feats[d.key])
            rng = demo_seed(rc.seed, d.key)
            picks[d.key] = (np.sort(rng.choice(k, min(rc.n_samples, k), replace=False)) if rc.mode == "random"
                            else np.arange(k))
    f_s = [feats[d.key][picks[d.key]] for d in demos]
    K = max(1, max(len(f) for f in f_s))
    f_samples = np.full((len(demos), K, len(names)), np.nan)
    mask = np.zeros((len(demos), K), bool)
    for i, f in enumerate(f_s):
        f_samples[i, :len(f)] = f
        mask[i, :len(f)] = True
    f_demo = demo_features(demos, names, feature_config)
    return SampleFeatures([d.key for d in demos], names, f_demo, f_samples, mask,
                          [np.asarray(d.xy) for d in demos],
                          PickedPositions([sample_sets[d.key] for d in demos], [picks[d.key] for d in demos]),
                          [np.asarray(sample_sets[d.key].decision)[picks[d.key]] for d in demos])
