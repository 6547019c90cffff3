"""The known-reward test's Fisher information: its closed form on a tiny case, and its prediction of the
recovery's angle error against repeated draws and fits."""
import numpy as np
import pytest

from irl.learning.recovery import cosine_on_scales, draw_demonstrations, fisher_information, linear_projection, recover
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


def test_recovery_is_invariant_to_the_features_units():
    """Raw features in other units (each column times a constant) give the same draws, fit and cosine: the
    scales absorb the units."""
    f = np.random.default_rng(2).uniform(0, 1, (20, 30, 3))
    theta = [3.0, 1.0, 2.0]
    a = recover(features(f), theta, 60, seed=4)
    b = recover(features(f * np.array([1e3, 0.01, 7.0])), theta, 60, seed=4)
    assert b["cosine"] == pytest.approx(a["cosine"], abs=1e-6)
    assert np.allclose(b["theta"], a["theta"], rtol=1e-4)


def test_linear_projection_returns_the_weights_of_a_linear_reward():
    """Scores -theta^T f / scale plus any constant per set are explained exactly (R^2 = 1); a reward that ranks
    by something no feature carries is explained badly."""
    rng = np.random.default_rng(5)
    f = rng.uniform(0, 2, (6, 40, 3))
    sf, scales, theta = features(f), np.array([2.0, 0.5, 1.0]), np.array([1.0, 4.0, 0.5])
    scores = [-(f[i] / scales) @ theta + rng.normal(0, 10) for i in range(len(f))]
    got, r2 = linear_projection(scores, sf, scales)
    assert np.allclose(got, theta) and r2 == pytest.approx(1.0)
    _, r2_noise = linear_projection([rng.normal(size=40) for _ in range(len(f))], sf, scales)
    assert r2_noise < 0.2


def test_cosine_on_scales_compares_weights_learned_on_other_normalisers():
    theta_star, scales = np.array([1.0, 2.0]), np.array([1.0, 1.0])
    # the same reward written on scales (10, 0.5): theta' = theta* * (10, 0.5)
    assert cosine_on_scales(theta_star * [10.0, 0.5], [10.0, 0.5], scales, theta_star) == pytest.approx(1.0)
    assert cosine_on_scales([2.0, 0.0], scales, scales, theta_star) == pytest.approx(1 / np.sqrt(5))


def test_drawn_demonstrations_follow_the_boltzmann_weights():
    """Two samples of cost 0 and 1 (theta* = 1, scale 1 after normalisation): the cheaper is drawn with
    probability e / (1 + e) = 0.731."""
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Demo:
        key: str
        xy: np.ndarray

    m = 400
    f = np.tile(np.array([[[0.0], [1.0]]]), (m, 1, 1))
    sf = SampleFeatures(keys=[f"d{i}" for i in range(m)], names=("f0",), f_demo=f[:, 0], f_samples=f,
                        mask=np.ones((m, 2), bool), xy_demo=[], xy_samples=[np.array([[[0.0, 0.0]], [[1.0, 1.0]]])] * m)
    drawn, scales = draw_demonstrations([Demo(k, np.zeros((1, 2))) for k in sf.keys], sf, [1.0], seed=0)
    share = np.mean([d.xy[0, 0] == 0.0 for d in drawn])
    assert scales == pytest.approx([1.0])
    assert share == pytest.approx(np.e / (1 + np.e), abs=3 * np.sqrt(0.731 * 0.269 / m))
