import numpy as np
import pytest

from irl.model.reward import LinearReward
from irl.learning.smirl import SMIRL, SMIRLConfig, objective

NAMES6 = ("a_lon", "j_lon", "a_lat", "v_des", "fut_dist", "fut_int_dist")


def _candidates(rng, m, k, nf):
    """(M, K, F) positive raw features from varied distributions, with unequal raw magnitudes."""
    gens = [lambda s: rng.gamma(2.0, 1.0, s), lambda s: rng.lognormal(0.0, 0.5, s),
            lambda s: rng.uniform(0.0, 3.0, s), lambda s: rng.chisquare(3, s),
            lambda s: rng.exponential(2.0, s), lambda s: rng.weibull(1.5, s)]
    raw = np.array([0.5, 20.0, 3.0, 100.0, 1.0, 7.0])[:nf]
    return np.stack([gens[j]((m, k)) for j in range(nf)], axis=-1) * raw


def _boltzmann_problem(rng, nf, m=100, k=300, keep_demo_in_samples=False):
    """Demonstrations drawn Boltzmann-rationally (beta = 1) from K+1 candidates under a known theta*."""
    f = _candidates(rng, m, k + 1, nf)
    scales = f.reshape(-1, nf).max(axis=0)
    # theta* tilts each feature by ~1-3 of its standard deviations: informative but inside the candidate cloud
    sig = (f / scales).std(axis=(0, 1))
    theta_star = 2.0 * np.linspace(0.5, 1.5, nf) / sig
    r = -(f / scales) @ theta_star
    p = np.exp(r - r.max(axis=1, keepdims=True))
    p /= p.sum(axis=1, keepdims=True)
    choice = (p.cumsum(axis=1) > rng.uniform(size=(m, 1))).argmax(axis=1)
    rows = np.arange(m)
    demo = f[rows, choice]
    if keep_demo_in_samples:
        samples = f  # the demonstration stays among its K+1 candidates
    else:
        keep = np.ones((m, k + 1), dtype=bool)
        keep[rows, choice] = False
        samples = f[keep].reshape(m, k, nf)
    return demo, samples, scales, theta_star


@pytest.mark.parametrize("nf,keep", [(4, False), (5, False), (6, False), (5, True)])
def test_recovers_known_reward(nf, keep):
    rng = np.random.default_rng([7, nf])
    demo, samples, scales, theta_star = _boltzmann_problem(rng, nf, keep_demo_in_samples=keep)
    reward, hist = SMIRL(SMIRLConfig(l1=0.0)).fit_arrays(demo, samples, None, NAMES6[:nf], scales)
    theta = reward.theta_array
    cos = theta @ theta_star / (np.linalg.norm(theta) * np.linalg.norm(theta_star))
    assert cos >= 0.95
    assert np.linalg.norm(theta) == pytest.approx(np.linalg.norm(theta_star), rel=0.2)
    assert hist.converged and hist.iterations < 100
    assert reward.scales == tuple(scales)
    # the fitted reward applies to raw features: the demonstrations beat their average sample
    assert (reward(demo) > reward(samples).mean(axis=1)).mean() > 0.9


def test_recovery_with_gradient_optimizer_matches_lbfgs():
    rng = np.random.default_rng(3)
    demo, samples, scales, _ = _boltzmann_problem(rng, 4, m=60, k=100)
    lb, hl = SMIRL(SMIRLConfig(l1=1e-3)).fit_arrays(demo, samples, None, NAMES6[:4], scales)
    gd, hg = SMIRL(SMIRLConfig(l1=1e-3, optimizer="gradient", learning_rate=50.0, max_iter=20000,
                               tol=1e-7)).fit_arrays(demo, samples, None, NAMES6[:4], scales)
    assert hg.info["optimizer"] == "gradient" and hg.converged
    np.testing.assert_allclose(gd.theta_array, lb.theta_array, rtol=1e-3, atol=1e-3)
    assert hg.curves["objective"][-1] == pytest.approx(hl.curves["objective"][-1], abs=1e-7)
    assert hg.iterations > hl.iterations  # the point of using a quasi-Newton method


def test_gradient_optimizer_stops_on_feature_gap():
    rng = np.random.default_rng(4)
    demo, samples, scales, _ = _boltzmann_problem(rng, 4, m=40, k=50)
    _, h = SMIRL(SMIRLConfig(l1=0.0, optimizer="gradient", epsilon=1e-3, learning_rate=50.0,
                             max_iter=5000)).fit_arrays(demo, samples, None, NAMES6[:4], scales)
    assert h.converged and "feature gap" in h.message
    assert h.curves["gap"][-1] < 1e-3 <= h.curves["gap"][-2]


def test_learning_curve_is_recorded_and_monotone():
    rng = np.random.default_rng(5)
    demo, samples, scales, _ = _boltzmann_problem(rng, 5, m=50, k=80)
    reward, h = SMIRL().fit_arrays(demo, samples, None, NAMES6[:5], scales)
    n = h.iterations + 1
    assert h.curves["objective"].shape == (n,) and h.curves["gap"].shape == (n,) and h.curves["theta"].shape == (n, 5)
    np.testing.assert_array_equal(h.curves["theta"][0], np.ones(5))
    np.testing.assert_array_equal(h.curves["theta"][-1], reward.theta_array)
    assert np.all(np.diff(h.curves["objective"]) >= -1e-12)  # L-BFGS-B accepts only ascent steps
    assert h.curves["gap"][-1] < 0.1 * h.curves["gap"][0]
    assert h.wall_time > 0 and h.n_evaluations >= h.iterations
    d = h.to_dict()
    assert len(d["curves"]["objective"]) == n and isinstance(d["curves"]["theta"][0], list)
    assert reward.metadata["method"] == "smirl" and reward.metadata["config"]["l1"] == 1e-3
    assert reward.metadata["iterations"] == h.iterations


def test_dominating_demonstrations_objective_bounded_with_demo_in_partition():
    rng = np.random.default_rng(6)
    m, k, nf = 30, 40, 4
    samples = rng.uniform(1.0, 2.0, size=(m, k, nf))
    demo = rng.uniform(0.0, 0.5, size=(m, nf))  # cheaper than every sample on every feature
    scales = np.full(nf, 2.0)
    cfg = SMIRLConfig(l1=0.0, max_iter=200)
    reward, h = SMIRL(cfg).fit_arrays(demo, samples, None, NAMES6[:nf], scales)
    assert np.all(np.isfinite(h.curves["objective"])) and np.all(h.curves["objective"] <= 0.0)
    assert h.curves["objective"][-1] > -1e-6                      # likelihood -> 1 from below
    assert reward.theta_array.min() > 10 * cfg.theta0   # pushed up
    # without the demonstration in Z the same data has an unbounded objective (it climbs above 0)
    obj_far, _, _ = objective(np.full(nf, 100.0), demo, samples, None, scales,
                              SMIRLConfig(include_demo_in_partition=False, l1=0.0))
    obj_near, _, _ = objective(np.full(nf, 10.0), demo, samples, None, scales,
                               SMIRLConfig(include_demo_in_partition=False, l1=0.0))
    assert obj_far > obj_near > 0
    # the l1 penalty bounds theta
    reg, hr = SMIRL(SMIRLConfig(l1=1e-2)).fit_arrays(demo, samples, None, NAMES6[:nf], scales)
    assert hr.converged and np.all(reg.theta_array < reward.theta_array)


@pytest.mark.parametrize("include_demo", [True, False])
def test_gradient_matches_finite_differences(include_demo):
    rng = np.random.default_rng(8)
    m, k, nf = 12, 20, 5
    demo = rng.gamma(2.0, 1.0, size=(m, nf))
    samples = rng.gamma(2.0, 1.0, size=(m, k, nf))
    mask = rng.uniform(size=(m, k)) < 0.7
    mask[:, 0] = True
    samples[~mask] = np.nan  # padding must not leak into the result
    scales = rng.uniform(1.0, 5.0, nf)
    cfg = SMIRLConfig(l1=0.05, beta=2.0, include_demo_in_partition=include_demo)
    theta = rng.uniform(0.1, 2.0, nf)
    obj, grad, _ = objective(theta, demo, samples, mask, scales, cfg)
    h = 1e-6
    fd = np.array([(objective(theta + h * e, demo, samples, mask, scales, cfg)[0]
                    - objective(theta - h * e, demo, samples, mask, scales, cfg)[0]) / (2 * h)
                   for e in np.eye(nf)])
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8)
    assert np.isfinite(obj)


def test_mask_excludes_samples_exactly():
    rng = np.random.default_rng(9)
    m, k, nf = 20, 30, 4
    demo = rng.gamma(2.0, 1.0, size=(m, nf))
    samples = rng.gamma(2.0, 1.0, size=(m, k, nf))
    scales = np.full(nf, 10.0)
    mask = np.zeros((m, k), dtype=bool)
    mask[:, :18] = True
    padded = samples.copy()
    padded[:, 18:] = np.nan
    r_mask, _ = SMIRL().fit_arrays(demo, padded, mask, NAMES6[:nf], scales)
    r_cut, _ = SMIRL().fit_arrays(demo, samples[:, :18], None, NAMES6[:nf], scales)
    np.testing.assert_allclose(r_mask.theta_array, r_cut.theta_array, rtol=1e-10, atol=1e-12)


def test_same_input_same_output():
    rng = np.random.default_rng(10)
    demo, samples, scales, _ = _boltzmann_problem(rng, 4, m=50, k=100)
    a, ha = SMIRL().fit_arrays(demo, samples, None, NAMES6[:4], scales)
    b, hb = SMIRL().fit_arrays(demo, samples, None, NAMES6[:4], scales)
    assert a.theta == b.theta
    np.testing.assert_array_equal(ha.curves["objective"], hb.curves["objective"])
    np.testing.assert_array_equal(ha.curves["theta"], hb.curves["theta"])


def test_fit_80x500x4_converges():   # its time is a benchmark figure (bench_known_reward.py), not a test
    rng = np.random.default_rng(11)
    demo, samples, scales, _ = _boltzmann_problem(rng, 4, m=80, k=500)
    _, h = SMIRL().fit_arrays(demo, samples, None, NAMES6[:4], scales)
    assert h.converged


def test_default_scales_are_the_demonstrations_maxima():
    rng = np.random.default_rng(12)
    demo = rng.uniform(0, 3, size=(10, 4))
    samples = rng.uniform(0, 5, size=(10, 20, 4))
    samples[:, :, 2] = 0.0
    demo[:, 2] = 0.0  # an all-zero feature gets scale 1, not 0
    reward, _ = SMIRL().fit_arrays(demo, samples, None, NAMES6[:4], None)
    expected = demo.max(0)   # fit_scales: the training demonstrations only, the rule of every method
    expected[2] = 1.0
    np.testing.assert_array_equal(reward.scales_array, expected)
    assert isinstance(reward, LinearReward)


def test_input_errors():
    rng = np.random.default_rng(13)
    demo = rng.uniform(size=(5, 4))
    samples = rng.uniform(size=(5, 6, 4))
    fit = SMIRL().fit_arrays
    with pytest.raises(ValueError, match="f_samples"):
        fit(demo, samples[:, :, :3], None, NAMES6[:4], np.ones(4))
    with pytest.raises(ValueError, match="names"):
        fit(demo, samples, None, NAMES6[:3], np.ones(4))
    with pytest.raises(ValueError, match="mask"):
        fit(demo, samples, np.ones((5, 5), bool), NAMES6[:4], np.ones(4))
    with pytest.raises(ValueError, match="scales"):
        fit(demo, samples, None, NAMES6[:4], np.array([1, 1, 0, 1.0]))
    bad = samples.copy()
    bad[3, 2, 1] = np.nan
    with pytest.raises(ValueError, match=r"demonstration\(s\) \[3\]"):
        fit(demo, bad, None, NAMES6[:4], np.ones(4))
    mask = np.ones((5, 6), bool)
    mask[2] = False
    with pytest.raises(ValueError, match=r"\[2\] have no valid sample"):
        SMIRL(SMIRLConfig(include_demo_in_partition=False)).fit_arrays(demo, samples, mask, NAMES6[:4], np.ones(4))
    # with the demonstration in Z an empty sample set is legal (it contributes nothing)
    SMIRL().fit_arrays(demo, samples, mask, NAMES6[:4], np.ones(4))
    with pytest.raises(ValueError, match="optimizer"):
        SMIRLConfig(optimizer="adam")
    with pytest.raises(ValueError, match="beta"):
        SMIRLConfig(beta=0.0)
