"""CIOC: the Laplace likelihood, its gradient, the positive-definiteness test, the expansion and a fit."""
import math

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from baselines.cioc import CIOC, CIOCConfig, demonstration_expansion
from baselines.controls import inverse_dynamics, rollout, rollout_error
from baselines.expansion import control_log_jacobian, expand
from baselines.laplace import BandedBatch, DenseBatch, Expansion, band_of, factor, loglik
from roundabout_env.features import NID_FEATURES, FeatureContext, compute_features


def _curve(n: int = 40, seed: int = 0) -> np.ndarray:
    """A drive along a bend with a speed change, rounded to the dataset's 1 mm."""
    t = np.arange(n) * 0.1
    s = 6.0 * t + 0.4 * t ** 2
    phi = s / 25.0
    xy = np.c_[25.0 * np.sin(phi), 25.0 * (1 - np.cos(phi))]
    return np.round(xy + np.random.default_rng(seed).normal(0, 0.01, xy.shape), 3)


CTX = FeatureContext(v_des=9.0)
SCALES = np.array([0.5, 0.5, 2.0, 10.0])


def test_rollout_reproduces_the_smoothed_demonstration():
    ct = inverse_dynamics(_curve())
    assert ct.dim == 2 * (40 - 2)
    assert rollout_error(ct) < 1e-9


def test_likelihood_gradient_matches_finite_differences():
    exp, _ = demonstration_expansion(_curve(), CTX, NID_FEATURES, SCALES)
    theta, theta_r = np.array([0.7, 0.3, 1.1, 0.9]), 0.05 * float(np.abs(exp.a).max())
    v, g, gr = loglik(exp, theta, theta_r)
    assert math.isfinite(v)
    eps = 1e-4   # central differences: error O(eps^2); smaller steps drown in the round-off of L ~ 1e2
    fd = [(loglik(exp, theta + eps * e, theta_r, False)[0] - loglik(exp, theta - eps * e, theta_r, False)[0]) / (2 * eps)
          for e in np.eye(4)]
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-5 * np.abs(fd).max())
    fd_r = (loglik(exp, theta, theta_r + eps, False)[0] - loglik(exp, theta, theta_r - eps, False)[0]) / (2 * eps)
    assert gr == pytest.approx(fd_r, rel=1e-4)
    # the batched evaluation (padding, selected inverse) gives the same figures
    other, _ = demonstration_expansion(_curve(31, seed=1), CTX, NID_FEATURES, SCALES)
    vb, gb, grb = BandedBatch.of([exp, other]).loglik(theta, theta_r)
    assert vb[0] == pytest.approx(v, rel=1e-10) and np.allclose(gb[0], g, rtol=1e-8) and grb[0] == pytest.approx(gr, rel=1e-8)
    assert vb[1] == pytest.approx(loglik(other, theta, theta_r)[0], rel=1e-10)


@pytest.mark.parametrize("half_band", [None, 2])
def test_laplace_equals_the_exact_gaussian_on_a_linear_quadratic_problem(half_band):
    rng = np.random.default_rng(3)
    d, f = 12, 3
    mats = []
    for _ in range(f):   # banded positive definite curvatures (half-width 2)
        m = rng.normal(size=(d, d))
        m = m @ m.T + d * np.eye(d)
        mats.append(np.where(np.abs(np.subtract.outer(np.arange(d), np.arange(d))) <= 2, m, 0.0) + 5 * np.eye(d))
    mu = rng.normal(size=d)
    a_t, mu_t = torch.as_tensor(np.stack(mats)), torch.as_tensor(mu)

    def cost(q):
        r = q - mu_t
        return 0.5 * torch.einsum("i,kij,j->k", r, a_t, r)

    q_demo = rng.normal(size=d)
    exp, banded = expand(cost, torch.as_tensor(q_demo), half_band)
    assert banded == (half_band is not None)
    theta = np.array([0.5, 1.5, 0.2])
    cov = np.linalg.inv(np.tensordot(theta, np.stack(mats), axes=1))
    assert loglik(exp, theta)[0] == pytest.approx(multivariate_normal(mu, cov).logpdf(q_demo), rel=1e-10)


def test_cholesky_rejects_an_indefinite_hessian_with_positive_determinant():
    curv = np.diag([-1.0, -2.0, 3.0])                  # -H with two negative eigenvalues: det = 6 > 0
    assert np.linalg.det(curv) > 0
    exp = Expansion(np.ones((1, 3)), band_of(curv[None], 3), np.zeros((3, 3)))
    assert factor(band_of(curv, 3)) is None
    assert loglik(exp, np.ones(1))[0] == -math.inf
    assert BandedBatch.of([exp]).loglik(np.ones(1), 0.0)[0][0] == -math.inf


def test_banded_expansion_in_positions_equals_the_control_space_likelihood():
    xy = _curve(60)   # long enough for the banded path (shorter horizons are taken dense at once)
    exp, st = demonstration_expansion(xy, CTX, NID_FEATURES, SCALES, hessian="exact")
    assert st["banded"]
    ct = inverse_dynamics(xy)
    s = torch.as_tensor(SCALES)
    cost_u = lambda u: compute_features(rollout(u.reshape(-1, 2), ct.p0, ct.v0), CTX, NID_FEATURES) / s  # noqa: E731
    # the dense Hessian in the controls, straight through the rollout, with Levine's -theta_r I on every control
    exp_u, banded = expand(cost_u, ct.u.reshape(-1), None, reg=band_of(np.eye(ct.dim), ct.dim))
    assert not banded
    theta = np.array([1.0, 0.5, 2.0, 1.0])
    r = 0.1 * float(np.abs(exp_u.a).max())
    assert loglik(exp, theta, r)[0] == pytest.approx(loglik(exp_u, theta, r)[0], rel=1e-7)
    assert exp.const == pytest.approx(control_log_jacobian(ct.dim))


def test_fit_reports_regularisation_and_returns_finite_weights(synthetic_training):
    reward, history = CIOC(CIOCConfig(max_outer=2, max_inner=30)).fit(synthetic_training)
    assert np.isfinite(reward.theta_array).all() and (reward.theta_array >= 0).all()
    assert reward.scales == tuple(synthetic_training.scales)
    info = history.info
    for key in ("theta_r", "needed_regularisation", "n_unevaluated", "unevaluated", "max_rollout_error_m"):
        assert key in info
    assert info["n_evaluated"] + info["n_unevaluated"] == len(synthetic_training.demonstrations)
    assert info["max_rollout_error_m"] < 1e-8
    assert np.isfinite(history.curve("loglik")).all()


def test_demonstrations_needing_more_than_max_reg_are_reported_not_fitted(synthetic_training):
    # Levine's exact Hessians: at theta0 the four synthetic demonstrations need theta_r between 1.3 and 5.4
    # (units of max_reg)
    reward, history = CIOC(CIOCConfig(max_outer=1, max_inner=5, max_reg=4.0, hessian="exact")).fit(synthetic_training)
    info = history.info
    assert info["n_evaluated"] >= 1 and info["n_unevaluated"] >= 1 and info["n_evaluated"] + info["n_unevaluated"] == 4
    assert all("max_reg" in why for why in info["unevaluated"].values())
    assert np.isfinite(reward.theta_array).all() and np.isfinite(info["theta_r"])
    with pytest.raises(ValueError, match="max_reg"):
        CIOC(CIOCConfig(max_outer=1, max_inner=5, max_reg=1.0, hessian="exact")).fit(synthetic_training)


def test_dense_batch_of_padded_expansions_equals_each_dense_likelihood():
    exps = [demonstration_expansion(_curve(n, seed=n), CTX, NID_FEATURES, SCALES, banded=False)[0] for n in (12, 17)]
    assert all(e.a.shape[1] == e.dim for e in exps)   # dense storage
    theta, theta_r = np.array([0.7, 0.3, 1.1, 0.9]), 0.05 * max(float(np.abs(e.a).max()) for e in exps)
    vb, gb, grb = DenseBatch.of(exps).loglik(theta, theta_r)
    for i, e in enumerate(exps):   # padding the smaller one to the larger's size changes nothing
        v, g, gr = loglik(e, theta, theta_r)
        assert vb[i] == pytest.approx(v, rel=1e-10) and np.allclose(gb[i], g, rtol=1e-8)
        assert grb[i] == pytest.approx(gr, rel=1e-8)
    eps = 1e-4   # the dense gradient against central differences
    batch = DenseBatch.of(exps)
    fd = [(batch.loglik(theta + eps * e, theta_r, False)[0] - batch.loglik(theta - eps * e, theta_r, False)[0]) / (2 * eps)
          for e in np.eye(4)]
    np.testing.assert_allclose(gb, np.array(fd).T, rtol=1e-4, atol=1e-5 * np.abs(fd).max())
    # an indefinite member is -inf in the batch, the others unaffected
    bad = Expansion(exps[0].b, -exps[0].a, exps[0].reg, exps[0].const)
    vb2 = DenseBatch.of([bad, exps[1]]).loglik(theta, 0.0, gradient=False)[0]
    assert vb2[0] == -math.inf and vb2[1] == pytest.approx(DenseBatch.of([exps[1]]).loglik(theta, 0.0)[0][0], rel=1e-12)


@pytest.mark.parametrize("n", [14, 60])   # dense and banded storage
def test_gauss_newton_hessian_is_twice_the_residual_jacobian_product(n):
    # a_lon = mean_t r_t^2 with r the longitudinal accelerations: H_GN = 2/N J_r^T J_r, J_r straight from the
    # kinematics (not through the per-step terms the expansion differentiates)
    from baselines.expansion import gauss_newton_expand
    from roundabout_env.features import batch_kinematics, per_step_terms
    xy = _curve(n)
    ct = inverse_dynamics(xy)
    head = torch.as_tensor(ct.xy[:2])
    q = torch.as_tensor(ct.xy[2:]).reshape(-1)
    full = lambda z: torch.cat([head, z.reshape(-1, 2)])   # noqa: E731
    terms = lambda z: per_step_terms(full(z), CTX, ("a_lon", "v_des"))   # noqa: E731
    exp, banded = gauss_newton_expand(terms, q)
    assert banded == (n == 60)
    jac = torch.func.jacrev(lambda z: batch_kinematics(full(z)[None]).a_lon[0])(q).numpy()   # (N, d)
    expected = 2.0 / n * jac.T @ jac
    from baselines.laplace import dense_of
    got = dense_of(exp.a[0])
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())
    # the gradient is the exact one; every Gauss-Newton Hessian is positive semi-definite
    exact = torch.func.jacrev(lambda z: terms(z).mean(dim=0))(q).numpy()
    np.testing.assert_allclose(exp.b, exact, rtol=1e-9, atol=1e-12 * np.abs(exact).max())
    for k in range(2):
        assert np.linalg.eigvalsh(dense_of(exp.a[k])).min() >= -1e-10 * np.abs(exp.a[k]).max()


def test_fit_keeps_every_demonstration_and_reaches_the_regularisation_tolerance(synthetic_training):
    reward, history = CIOC(CIOCConfig()).fit(synthetic_training)
    info = history.info
    assert info["n_unevaluated"] == 0 and info["n_evaluated"] == len(synthetic_training.demonstrations)
    assert info["theta_r"] <= CIOCConfig().reg_tol and not info["theta_r_stalled"]
    assert history.converged and info["not_pd_at_final_theta_without_reg"] == 0


def test_newton_polish_lands_on_the_minimum_of_a_smooth_function():
    from baselines.lbfgs import minimize_lbfgs, polish_newton
    rot = np.linalg.qr(np.array([[1.0, 2.0, 0.0], [0.5, 1.0, 1.0], [0.0, 1.0, 3.0]]))[0]
    a = rot @ np.diag([3.0, 1.0, 1e-3]) @ rot.T                           # one flat direction
    b = np.array([1.0, -2.0, 0.3])
    exact = np.linalg.solve(a, b)
    fun = lambda x: (0.5 * x @ a @ x - b @ x + 0.1 * np.sum((x - exact) ** 4),   # noqa: E731
                     a @ x - b + 0.4 * (x - exact) ** 3)
    res = minimize_lbfgs(fun, np.zeros(3), ftol=1e-9)        # stopped early on the relative reduction
    assert np.abs(res.x - exact).max() > 1e-7
    x, f, evals = polish_newton(fun, res.x)
    np.testing.assert_allclose(x, exact, rtol=1e-9, atol=1e-9)
    assert f <= res.fun + 1e-12 and evals > 1


@pytest.mark.parametrize("n", [20, 60, 150])
def test_the_smoothed_accelerations_do_not_see_six_directions_of_each_axis(n):
    # why CIOC keeps a floor of the regulariser (CIOCConfig.reg_floor): the Savitzky-Golay acceleration of the
    # free positions p_2 .. p_(N-1) has a six-dimensional null space whatever the horizon
    from roundabout_env.kinematics import savgol_operators
    s2 = savgol_operators(n)[2][:, 2:]
    sv = np.linalg.svd(s2, compute_uv=False)
    assert (sv < 1e-10 * sv.max()).sum() == 6


def test_only_the_iteration_limit_counts_as_hitting_the_cap(synthetic_training, monkeypatch):
    # two L-BFGS iterations (1 x 2) cannot reach the tolerances: the fit stopped at its cap
    _, capped = CIOC(CIOCConfig(max_outer=1, max_inner=2)).fit(synthetic_training)
    assert capped.message == "iteration limit" and capped.hit_cap and not capped.converged
    assert capped.status == "hit cap"
    # a failed line search well inside the cap is "not converged": the fit stopped on its own, not at the cap
    import baselines.cioc as cioc
    from baselines.lbfgs import LBFGSResult
    monkeypatch.setattr(cioc, "minimize_lbfgs", lambda fun, x0, **kw: LBFGSResult(
        np.asarray(x0), fun(np.asarray(x0))[0], 3, 4, False, "line search failed"))
    _, failed = CIOC(CIOCConfig()).fit(synthetic_training)
    assert not failed.hit_cap and not failed.converged and failed.status == "not converged"
