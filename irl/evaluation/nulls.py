"""The set-based null rows of every table: what the sample set alone gives, whatever the reward.

- "Random": a uniformly random sample of each set, reported as its expectation (the mean over the set of
  MED, ADE, FDE and feature deviation), so it adds no randomness of its own. Its likelihood is that of a
  constant reward, -log(1 + K_i) per demonstration (every member of the partition set equally likely).
- "Closest": the sample of each set nearest the demonstration in MED, the floor no reward over this set can go
  below. It is an oracle, not a reward: it has no likelihood (NaN).

The reward "no learning" (uniform theta) is a method, :mod:`irl.learning.null`.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from irl.evaluation.metrics import Evaluation, evaluate, feature_deviation, sample_errors

RANDOM, CLOSEST = "Random", "Closest"
LABELS = {RANDOM: "Random (expected)", CLOSEST: "Closest (floor)"}


def set_errors(sf) -> dict[str, np.ndarray]:
    """MED, ADE and FDE of every sample of every set: (M, K) arrays, NaN where the mask has no sample."""
    out = {k: np.full(sf.mask.shape, np.nan) for k in ("med", "ade", "fde")}
    for i in range(len(sf)):   # one vectorised (K, N) computation per set
        k = int(sf.mask[i].sum())
        for name, v in zip(("med", "ade", "fde"), sample_errors(sf.xy_demo[i], sf.xy_samples[i][:k])):
            out[name][i, :k] = v
    return out


def null_evaluations(sf, errors: dict[str, np.ndarray] | None = None) -> dict[str, Evaluation]:
    """The Random and Closest rows of one test set (``sf``: its SampleFeatures; ``errors``: its
    :func:`set_errors` if already computed)."""
    errors = errors if errors is not None else set_errors(sf)
    m = len(sf)
    common = dict(f_demo=sf.f_demo, f_samples=sf.f_samples, mask=sf.mask, xy_demo=sf.xy_demo,
                  xy_samples=sf.xy_samples, names=sf.names)
    constant = evaluate(rewards_demo=np.zeros(m), rewards_samples=np.zeros(sf.mask.shape), method=RANDOM, **common)
    dev = feature_deviation(sf.f_demo, np.where(sf.mask[..., None], sf.f_samples, np.nan))
    random = replace(constant, feature_deviation=np.nanmean(dev, axis=1),
                     **{k: np.nanmean(v, axis=1) for k, v in errors.items()})
    # the oracle's "reward" is minus the distance to the demonstration (0 for the demonstration itself)
    closest = evaluate(rewards_demo=np.zeros(m), rewards_samples=np.where(sf.mask, -np.nan_to_num(errors["med"]), 0.0),
                       method=CLOSEST, **common)
    closest = replace(closest, log_likelihood=np.full(m, np.nan))
    return {RANDOM: random, CLOSEST: closest}


def worst_med(errors: dict[str, np.ndarray]) -> np.ndarray:
    """(M,) MED of each set's farthest sample: with Closest and Random, the spread the set leaves a reward."""
    return np.nanmax(errors["med"], axis=1)
