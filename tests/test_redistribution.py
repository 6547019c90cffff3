"""Re-distribution of samples in feature space and density weights."""
import numpy as np
import pytest

from irl.learning.redistribution import bin_index, density_weights, normalise, redistribute


def skewed(K=4000, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.exponential(1.0, K), rng.exponential(0.3, K) ** 2, rng.normal(0, 1, K)]


def test_redistribute_flattens_a_skewed_histogram():
    f = skewed()
    cells = bin_index(f, 3)
    before = np.bincount(np.unique(cells, return_inverse=True)[1])
    assert before.max() / before.min() > 50
    idx = redistribute(f, 600, np.random.default_rng(1), bins=3)
    assert idx.shape == (600,) and idx.min() >= 0 and idx.max() < len(f)
    occupied = np.unique(cells)
    after = np.array([(cells[idx] == c).sum() for c in occupied])
    assert after.min() >= 600 // len(occupied) and after.max() <= 600 // len(occupied) + 1
    # dense bins are subsampled without duplicates
    big = occupied[before.argmax()]
    members = idx[cells[idx] == big]
    assert len(np.unique(members)) == len(members)


def test_redistribute_is_deterministic_and_checks_input():
    f = skewed(500)
    a = redistribute(f, 200, np.random.default_rng(3), bins=(2, 3, 4))
    b = redistribute(f, 200, np.random.default_rng(3), bins=(2, 3, 4))
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="shape"):
        redistribute(f[:, 0], 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="NaN"):
        redistribute(np.array([[np.nan, 1.0]]), 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="bins"):
        redistribute(f, 10, np.random.default_rng(0), bins=0)


def test_histogram_weights_equalise_bins():
    f = skewed()
    w = density_weights(f, "histogram", bins=3)
    assert w.shape == (len(f),) and np.isclose(w.mean(), 1.0) and (w > 0).all()
    cells = bin_index(f, 3)
    per_bin = np.array([w[cells == c].sum() for c in np.unique(cells)])
    assert np.allclose(per_bin, per_bin[0])


def test_kernel_weights_favour_sparse_regions():
    rng = np.random.default_rng(2)
    x = np.r_[rng.normal(0.0, 0.05, 1800), rng.uniform(0.0, 1.0, 200)][:, None]
    w = density_weights(x, "kernel")
    assert w[1800:].mean() > 3 * w[:1800].mean()
    # weighted, the sample looks much closer to uniform: its weighted mean moves towards the range's middle
    z = normalise(x)[:, 0]
    assert abs(np.average(z, weights=w) - 0.5) < abs(z.mean() - 0.5) / 2
    with pytest.raises(ValueError, match="method"):
        density_weights(x, "knn")


def test_redistribute_sets_on_real_features():
    """Per-demonstration re-distribution on roundabout_env.features of sampler output (synthetic roundabout)."""
    from irl.data.demonstrations import load_demonstrations
    from roundabout_env.features import NID_FEATURES
    from irl.learning.redistribution import density_weight_sets, redistribute_sets
    from irl.learning.sample_features import set_features
    from irl.sampler import SamplerConfig, sample_split
    from roundabout_env.synthetic import default_root
    demos = load_demonstrations(default_root(), "SMIRL_Synthetic_Roundabout", "NID", progress=False).split("test")[:2]
    sets = sample_split(demos, SamplerConfig(), seed=0, workers=1, cache=False, progress=False)
    feats = set_features(demos, sets)
    assert all(feats[d.key].shape == (len(sets[d.key]), len(NID_FEATURES)) for d in demos)
    idx = redistribute_sets(demos, feats, n_out=500, seed=0)
    again = redistribute_sets(demos[::-1], feats, n_out=500, seed=0)   # order-independent
    for d in demos:
        i = idx[d.key]
        assert i.shape == (500,) and np.array_equal(i, again[d.key]) and i.max() < len(sets[d.key])
        assert 50 <= len(np.unique(i)) <= 500
        # the rare high-cost region gains weight: the mean of the re-distributed features moves up
        f = normalise(feats[d.key])
        assert (f[i].mean(0) >= f.mean(0) - 0.02).sum() >= 3
    w = density_weight_sets(demos, feats)
    assert all(np.isclose(w[d.key].mean(), 1.0) for d in demos)
    with pytest.raises(ValueError, match="no sample features"):
        redistribute_sets(demos, {})


def test_density_resampling_flattens_a_dense_cluster():
    from irl.learning.redistribution import density_resample
    rng = np.random.default_rng(0)
    f = np.r_[rng.normal(0.1, 0.01, (900, 2)), rng.uniform(0, 1, (100, 2))]   # 90 % in one corner
    idx = density_resample(f, 500, np.random.default_rng(1))
    assert idx.shape == (500,) and (np.diff(idx) >= 0).all()
    assert (idx < 900).mean() < 0.6       # the cluster no longer dominates the partition sum
    assert np.array_equal(idx, density_resample(f, 500, np.random.default_rng(1)))
