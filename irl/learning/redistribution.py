"""Sample re-distribution in feature space (paper, section II-C), and density weights beside it.

The paper's step: divide the normalised feature space into uniform bins and resample every
occupied bin to about the same count, so that the partition-function estimate is not dominated
by the regions where the sampler happens to put many trajectories. The principled alternative is
importance weighting by ``1 / rho(f)`` with ``rho`` a density estimate (the same histogram or a
Gaussian kernel estimate). The trainer sees it as a resampled set too (:func:`density_resample`: draws with
probability proportional to the weights), so that every method and metric keeps plain (M, K, F) arrays.

Few bins per dimension: with F = 6 features, 4 bins already make 4096 cells, most of them empty.
"""
from __future__ import annotations

import numpy as np


def normalise(features: np.ndarray) -> np.ndarray:
    """Features (K, F) scaled to [0, 1] per column (constant columns map to 0)."""
    f = _check(features)
    lo, hi = f.min(0), f.max(0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return (f - lo) / span


def bin_index(features: np.ndarray, bins: int | tuple[int, ...] = 4) -> np.ndarray:
    """(K,) flat index of each sample's cell in a uniform grid of ``bins`` per dimension."""
    f = normalise(features)
    b = np.broadcast_to(np.asarray(bins, int), (f.shape[1],))
    if (b < 1).any():
        raise ValueError(f"bins must be >= 1 per dimension, got {bins}")
    cell = np.minimum((f * b).astype(np.int64), b - 1)
    return np.ravel_multi_index(cell.T, tuple(b)) if f.shape[1] else np.zeros(len(f), np.int64)


def redistribute(features: np.ndarray, n_out: int, rng: np.random.Generator, bins: int | tuple[int, ...] = 4
                 ) -> np.ndarray:
    """Indices (n_out,) into the K samples, with about ``n_out / n_occupied`` from every occupied bin.

    Within a bin samples are drawn without replacement; a bin with fewer members than its quota
    contributes all of them once and the rest of its quota with replacement (so small bins are
    up-weighted, as in the paper's re-sampling). Indices are returned sorted.
    """
    f = _check(features)
    if n_out < 1:
        raise ValueError(f"n_out must be positive, got {n_out}")
    cells = bin_index(f, bins)
    occupied, inverse = np.unique(cells, return_inverse=True)
    B = len(occupied)
    quota = np.full(B, n_out // B)
    quota[rng.permutation(B)[: n_out % B]] += 1
    order = np.argsort(inverse, kind="stable")
    starts = np.r_[0, np.cumsum(np.bincount(inverse, minlength=B))]
    out = []
    for b in range(B):
        members = order[starts[b]:starts[b + 1]]
        q = quota[b]
        if q == 0:
            continue
        if q <= len(members):
            out.append(rng.choice(members, q, replace=False))
        else:
            out.append(members)
            out.append(rng.choice(members, q - len(members), replace=True))
    return np.sort(np.concatenate(out))


def density_weights(features: np.ndarray, method: str = "histogram", bins: int | tuple[int, ...] = 4,
                    bandwidth: float | None = None) -> np.ndarray:
    """(K,) weights proportional to ``1 / rho(f)``, normalised to mean 1.

    method "histogram": rho = the count of the sample's bin (equivalent in expectation to
    :func:`redistribute`); "kernel": a Gaussian kernel density on the normalised features with
    Scott's bandwidth ``K^(-1/(F+4))`` unless ``bandwidth`` is given.
    """
    f = _check(features)
    if method == "histogram":
        cells = bin_index(f, bins)
        _, inverse, counts = np.unique(cells, return_inverse=True, return_counts=True)
        rho = counts[inverse].astype(float)
    elif method == "kernel":
        z = normalise(f)
        K, F = z.shape
        h = bandwidth if bandwidth is not None else K ** (-1.0 / (F + 4))
        if h <= 0:
            raise ValueError(f"bandwidth must be positive, got {h}")
        rho = np.empty(K)
        for lo in range(0, K, 1024):   # chunks keep the (chunk, K) distance matrix small
            d2 = ((z[lo:lo + 1024, None] - z[None]) ** 2).sum(-1)
            rho[lo:lo + 1024] = np.exp(-0.5 * d2 / h ** 2).sum(1)
    else:
        raise ValueError(f"unknown density method {method!r} (use 'histogram' or 'kernel')")
    w = 1.0 / rho
    return w * (len(w) / w.sum())


def density_resample(features: np.ndarray, n_out: int, rng: np.random.Generator, method: str = "kernel",
                     bins: int | tuple[int, ...] = 4) -> np.ndarray:
    """Indices (n_out,) drawn with replacement with probability proportional to ``1 / rho(f)``: a sum
    of exp(R) over them estimates the density-weighted partition sum (sorted, like :func:`redistribute`)."""
    if n_out < 1:
        raise ValueError(f"n_out must be positive, got {n_out}")
    w = density_weights(features, method, bins)
    return np.sort(rng.choice(len(w), n_out, replace=True, p=w / w.sum()))


def _check(features) -> np.ndarray:
    f = np.asarray(features, float)
    if f.ndim != 2 or len(f) == 0:
        raise ValueError(f"features must be a non-empty (K, F) array, got shape {f.shape}")
    if not np.isfinite(f).all():
        raise ValueError("features contain NaN or inf")
    return f


# --- per demonstration, on the real features ------------------------------------------------------

DEFAULT_BINS = 3   # per feature: 3^4 = 81 cells for NID, 3^6 = 729 for ID (most empty; see the module doc)


def redistribute_sets(demos, features: dict[str, np.ndarray], n_out: int = 500,
                      bins: int | tuple[int, ...] = DEFAULT_BINS, seed: int = 0, mode: str = "bins"
                      ) -> dict[str, np.ndarray]:
    """Re-distributed sample indices (n_out,) per demonstration key (paper, section II-C).

    Bins are uniform over each demonstration's own sample range per feature (so ``bins`` is per
    demonstration, not global). ``features``: each demonstration's sample features (K, F) by key, from
    :func:`irl.learning.sample_features.set_features`.
    The generator of a demonstration depends on (seed, key) only, so the result does not depend on
    which other demonstrations are passed. Use ``sample_sets[key].subset(idx)`` or index the features.
    ``mode`` "density" draws by kernel-density weights instead (:func:`density_resample`).
    """
    from irl.sampler.split import demo_seed
    if mode not in ("bins", "density"):
        raise ValueError(f"re-distribution mode must be 'bins' or 'density', got {mode!r}")
    out = {}
    for d in demos:
        if len(_features_of(features, d)) == 0:
            raise ValueError(f"demonstration {d.key}: no samples to re-distribute")
        rng = demo_seed(seed, d.key)
        f = _features_of(features, d)
        out[d.key] = redistribute(f, n_out, rng, bins) if mode == "bins" else density_resample(f, n_out, rng)
    return out


def density_weight_sets(demos, features: dict[str, np.ndarray], method: str = "histogram",
                        bins: int | tuple[int, ...] = DEFAULT_BINS) -> dict[str, np.ndarray]:
    """Weights (K,) ~ 1 / rho(f) per demonstration key: the density-weighted alternative to
    :func:`redistribute_sets` (weight each sample's exp(R) in the partition sum by it)."""
    return {d.key: density_weights(_features_of(features, d), method, bins) for d in demos}


def _features_of(features, demo):
    try:
        return features[demo.key]
    except KeyError:
        raise ValueError(f"no sample features for demonstration {demo.key}") from None
