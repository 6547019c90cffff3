"""The known-reward test's Fisher information: its closed form on a tiny case, and its prediction of the
recovery's angle error against repeated draws and fits."""
import numpy as np
import pytest

from irl.learning.recovery import fisher_information, recover
from irl.learning.sample_features import SampleFeatures


def features(f_samples: np.ndarray) -> SampleFeatures:
    m, k, f = f_samples.shape
    return SampleFeatures(keys=[f"set{i}" for i in range(m)], names=tuple(f"f{j}" for j in range(f)),
                          f_demo=f_samples[:, 0], f_samples=f_samples, mask=np.ones((m, k), bool),
                          xy_demo=[], xy_samples=[])


def test_two_sample_sets_have_the_closed_form_information():
    # set A varies feature 0 only, set B feature 1 only, by 1 (the scales are 1): each set's Boltzmann
    # covariance is q e e^T with q = p (1 - p), p = 1 / (1 + e) the weight of the costlier sample (theta* = 1, 1)
    sf = features(np.array([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [0.0, 1.0]]]))
    q = np.exp(-1) / (1 + np.exp(-1)) ** 2
    out = fisher_information(sf, [1.0, 1.0], n_demos=6)          # three demonstrations per set
    assert np.allclose(out["information"], 3 * q * np.eye(2))
    # F^-1 = I / (3q); projected orthogonal to theta*: trace 1 / (3q); over |theta*| = sqrt 2
    assert out["angle_rms"] == pytest.approx(np.sqrt(1 / (3 * q)) / np.sqrt(2))
    assert out["angle_worst"] == pytest.approx(out["angle_rms"])   # one direction orthogonal to theta* in 2-D
    assert abs(out["worst"] @ [1.0, 1.0]) < 1e-12


def test_a_direction_no_set_varies_along_is_not_identified():
    f = np.random.default_rng(0).uniform(0, 1, (5, 20, 3))
    f[..., 2] = 2 * f[..., 0]                                      # feature 2 moves with feature 0 in every set
    out = fisher_information(features(f), [1.0, 1.0, 1.0])
    assert out["angle_rms"] == np.inf and out["angle_worst"] == np.inf


def test_predicted_angle_error_matches_repeated_recoveries():
    sf = features(np.random.default_rng(1).uniform(0, 1, (40, 50, 3)))
    theta = np.array([3.0, 1.0, 2.0])
    predicted = fisher_information(sf, theta, n_demos=200)["angle_rms"]
    angles = [np.arccos(min(1.0, recover(sf, theta, 200, seed)["cosine"])) for seed in range(100)]
    assert np.sqrt(np.mean(np.square(angles))) == pytest.approx(predicted, rel=0.2)
    # four times the demonstrations halve the predicted error
    assert fisher_information(sf, theta, n_demos=800)["angle_rms"] == pytest.approx(predicted / 2, rel=0.02)


def test_bad_theta_star_or_demonstration_count_is_refused():
    sf = features(np.random.default_rng(0).uniform(0, 1, (2, 3, 2)))
    with pytest.raises(ValueError, match="theta"):
        fisher_information(sf, [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="n_demos"):
        fisher_information(sf, [1.0, 1.0], n_demos=0)
