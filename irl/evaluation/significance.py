"""Paired comparison of one method against the others, per test demonstration.

For each other method: the mean difference of a per-demonstration figure (MED, log-likelihood), a 95 %
percentile-bootstrap interval of that mean (seeded, resampling demonstrations), and a two-sided Wilcoxon
signed-rank p-value, Holm-corrected over the methods compared in one table.

Over several seeds (each with its own train/test split and samples) a demonstration can be tested in several
of them: its differences are averaged over the seeds in which it was tested, and the demonstration is the unit
the bootstrap resamples and the Wilcoxon test ranks. The seeds' draws of one demonstration are not independent
observations, so they are not counted as such.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy.stats import wilcoxon

N_RESAMPLES = 10_000
LEVEL = 0.95


def bootstrap_interval(values: np.ndarray, n_resamples: int = N_RESAMPLES, level: float = LEVEL,
                       seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of ``values`` (n,): ``n_resamples`` resamples with
    replacement, drawn at once as an (n_resamples, n) index array."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or len(values) == 0 or not np.isfinite(values).all():
        raise ValueError(f"need a non-empty 1-d array of finite values, got shape {values.shape}")
    if not 0 < level < 1 or n_resamples < 1:
        raise ValueError(f"level must be in (0, 1) and n_resamples >= 1, got {level}, {n_resamples}")
    idx = np.random.default_rng(seed).integers(0, len(values), size=(n_resamples, len(values)))
    means = values[idx].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def wilcoxon_p(differences: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p-value of paired differences (zeros dropped, scipy's default); 1 when
    every difference is zero (nothing to rank)."""
    d = np.asarray(differences, dtype=np.float64)
    if not np.any(d != 0):
        return 1.0
    return float(wilcoxon(d).pvalue)


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values: the i-th smallest of m times (m - i + 1), made monotone, at most 1."""
    p = np.asarray(p_values, dtype=np.float64)
    order = np.argsort(p, kind="stable")
    m = len(p)
    stepped = np.maximum.accumulate(p[order] * (m - np.arange(m)))
    out = np.empty(m)
    out[order] = np.minimum(stepped, 1.0)
    return out


def pool_by_demonstration(per_seed: Sequence[tuple[Sequence[str], np.ndarray]]) -> tuple[list[str], np.ndarray]:
    """(keys, values) of several seeds pooled by demonstration: each key's mean over the seeds that have it,
    keys in order of first appearance."""
    sums: dict[str, float] = {}
    counts: dict[str, int] = {}
    for keys, values in per_seed:
        values = np.asarray(values, dtype=np.float64)
        if len(keys) != len(values):
            raise ValueError(f"{len(keys)} keys for {len(values)} values")
        for k, v in zip(keys, values):   # bookkeeping over a few hundred keys, not a hot path
            sums[k] = sums.get(k, 0.0) + v
            counts[k] = counts.get(k, 0) + 1
    keys = list(sums)
    return keys, np.array([sums[k] / counts[k] for k in keys])


@dataclass(frozen=True)
class Paired:
    """One row: ``method`` against ``other`` on ``metric``; difference = method - other, per demonstration."""

    method: str
    other: str
    metric: str
    n_demonstrations: int
    mean: float
    low: float
    high: float
    p: float
    p_holm: float

    def to_dict(self) -> dict:
        return asdict(self)


def paired_comparisons(method: str, values: Mapping[str, Sequence[tuple[Sequence[str], np.ndarray]]],
                       metric: str, n_resamples: int = N_RESAMPLES, seed: int = 0) -> list[Paired]:
    """``method`` against every other method of ``values`` (method -> per seed (keys, per-demonstration
    values)): differences ``method - other`` per demonstration and seed, pooled by demonstration, then the
    bootstrap interval and the Holm-corrected Wilcoxon p-values over the others. A method whose values are not
    finite (no likelihood: the Closest oracle) is left out."""
    if method not in values:
        raise ValueError(f"{method!r} is not among the compared methods {', '.join(values)}")
    rows = []
    for other, runs in values.items():
        if other == method:
            continue
        diffs = []
        for (keys, a), (keys_b, b) in zip(values[method], runs):
            if list(keys) != list(keys_b):
                raise ValueError(f"{method} and {other} were not scored on the same demonstrations")
            diffs.append((keys, np.asarray(a, float) - np.asarray(b, float)))
        _, d = pool_by_demonstration(diffs)
        if not np.isfinite(d).all():
            continue
        lo, hi = bootstrap_interval(d, n_resamples, seed=seed)
        rows.append([other, len(d), float(d.mean()), lo, hi, wilcoxon_p(d)])
    adjusted = holm([r[-1] for r in rows]) if rows else []
    return [Paired(method, o, metric, n, m, lo, hi, p, float(ph))
            for (o, n, m, lo, hi, p), ph in zip(rows, adjusted)]
