"""Each baseline against an answer known independently of its code: CIOC's likelihood on a linear-quadratic
problem with a closed-form maximum, Opt-IRL moving towards the weights whose forward optimum it is given, GCL's
cost step ranking a known-better trajectory above a worse one."""
import numpy as np
import pytest
import torch
from scipy.optimize import minimize

from baselines.laplace import Expansion, band_of, loglik


# ------------------------------------------------------------------ CIOC: linear-quadratic, closed form
def lq_expansions(theta_star: np.ndarray, n_demos: int, seed: int, width: int | None = None,
                  feature_scale=(1.0, 1.0)) -> tuple[list[Expansion], np.ndarray]:
    """Costs c_k(u) = s_k |P_k u|^2 / 2 on d = 6 controls, P_1 two coordinates and P_2 the other four, and
    demonstrations u ~ exp(-theta*^T c(u)) at s = 1, a Gaussian of precision theta*_k on block k: the Laplace
    approximation is exact, and the maximum-likelihood weights are theta_k = N d_k / (s_k sum_i |P_k u_i|^2).
    The blocks are interleaved (coordinates 0, 3 and 1, 2, 4, 5) so that a band of half-width 1 is not diagonal."""
    d = 6
    blocks = [np.array([0, 3]), np.array([1, 2, 4, 5])]
    masks = np.zeros((2, d))
    for k, b in enumerate(blocks):
        masks[k, b] = feature_scale[k]
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n_demos, d)) / np.sqrt(theta_star @ (masks != 0))
    w = width or d
    exps = [Expansion(b=masks * ui, a=band_of(np.stack([np.diag(m) for m in masks]), w),
                      reg=band_of(np.eye(d), w)) for ui in u]
    closed = np.array([n_demos * len(b) / (feature_scale[k] * (u[:, b] ** 2).sum()) for k, b in enumerate(blocks)])
    return exps, closed


def fit_laplace(exps: list[Expansion]) -> np.ndarray:
    """theta maximising CIOC's summed Laplace log-likelihood (in log theta, with its analytic gradient)."""
    def objective(x):
        theta = np.exp(x)
        parts = [loglik(e, theta) for e in exps]
        return -sum(p[0] for p in parts), -sum(p[1] for p in parts) * theta
    return np.exp(minimize(objective, np.zeros(2), jac=True, method="L-BFGS-B", options={"gtol": 1e-10}).x)


@pytest.mark.parametrize("width", [None, 2])   # the dense path and the banded one (half-width 1)
def test_cioc_likelihood_has_the_closed_form_maximum_of_a_linear_quadratic_problem(width):
    theta_star = np.array([2.0, 0.5])
    exps, closed = lq_expansions(theta_star, n_demos=50, seed=0, width=width)
    assert fit_laplace(exps) == pytest.approx(closed, rel=1e-5)
    # and the maximum-likelihood weights approach theta* as demonstrations accumulate
    # (relative standard error sqrt(2 / (N d_k)) = 0.045 for the 2-coordinate block: 3 of them)
    exps, closed = lq_expansions(theta_star, n_demos=500, seed=1, width=width)
    assert fit_laplace(exps) == pytest.approx(theta_star, rel=0.135)


def test_cioc_likelihood_value_is_the_gaussian_density():
    """At the demonstration (b = A u), L = log N(u; 0, A^-1) of the exact Gaussian."""
    theta = np.array([2.0, 0.5])
    (e,), _ = lq_expansions(theta, n_demos=1, seed=3)
    a = np.diag(theta @ (e.b != 0) * 1.0)
    u = np.linalg.solve(a, theta @ e.b)
    expected = -0.5 * u @ a @ u + 0.5 * np.log(np.linalg.det(a)) - 3 * np.log(2 * np.pi)
    assert loglik(e, theta, gradient=False)[0] == pytest.approx(expected, rel=1e-12)


def test_cioc_weights_follow_a_feature_scaling():
    """Scaling feature k by s_k scales its maximum-likelihood weight by 1 / s_k (the reward is unchanged)."""
    theta_star = np.array([2.0, 0.5])
    base = fit_laplace(lq_expansions(theta_star, 50, seed=2)[0])
    scaled = fit_laplace(lq_expansions(theta_star, 50, seed=2, feature_scale=(10.0, 0.1))[0])
    assert scaled == pytest.approx(base / np.array([10.0, 0.1]), rel=1e-5)


# ------------------------------------------------------------------ GCL: its cost step ranks a better trajectory higher
def straight(speed: np.ndarray) -> np.ndarray:
    """(N, 2) positions along the x axis at the given speeds (0.1 s steps)."""
    return np.c_[np.r_[0.0, np.cumsum(speed[:-1]) * 0.1], np.zeros(len(speed))]


def test_gcl_cost_step_ranks_the_demonstrated_style_above_the_background():
    """Demonstrations cruise at 8 m/s (v_des), the background batch (the policy's rollouts) oscillates; after GCL's
    importance-sampled cost steps (a uniform q), unseen trajectories of each kind are ranked the same way."""
    from baselines.gcl import cost_objective
    from baselines.gcl_reward import GCLReward, step_inputs, trajectory_returns
    from irl.executor import one_thread

    rng = np.random.default_rng(0)
    n, t = 60, np.arange(60) * 0.1

    def smooth_batch(k):
        return np.stack([straight(np.full(n, 8.0 + rng.normal(0, 0.1))) for _ in range(k)])

    def jerky_batch(k):
        return np.stack([straight(8.0 + rng.uniform(1.5, 3.0) * np.sin(2 * np.pi * t / rng.uniform(1.0, 2.0)))
                         for _ in range(k)])

    demos, background = smooth_batch(8), jerky_batch(16)
    held_smooth, held_jerky = smooth_batch(10), jerky_batch(10)
    reward = GCLReward.create(interactive=False, hidden=(16, 16), seed=0)
    x_demo, x_back = step_inputs(demos, 8.0), step_inputs(np.concatenate([background, demos]), 8.0)
    reward.net.set_normalizer(torch.cat([x_demo, x_back]).reshape(-1, x_demo.shape[-1]))
    m_demo, m_back = torch.ones(x_demo.shape[:2]), torch.ones(x_back.shape[:2])
    from roundabout_env.features import FeatureContext
    ctx = FeatureContext(v_des=8.0)
    gap_before = reward.score(held_smooth, ctx).mean() - reward.score(held_jerky, ctx).mean()
    opt = torch.optim.Adam(reward.net.parameters(), lr=1e-2)
    with one_thread():   # tiny tensors: threads only contend
        for _ in range(100):
            opt.zero_grad()
            loss = -cost_objective(trajectory_returns(reward.net, x_demo, m_demo),
                                   trajectory_returns(reward.net, x_back, m_back), torch.zeros(len(x_back)))
            loss.backward()
            opt.step()
    better, worse = reward.score(held_smooth, ctx), reward.score(held_jerky, ctx)
    assert better.min() > worse.max(), (better, worse)
    assert better.mean() - worse.mean() > gap_before + 1.0   # learned, not the initial network's preference


# ------------------------------------------------------------------ Opt-IRL: from its own forward optimum
def test_opt_irl_moves_towards_the_weights_whose_forward_optimum_it_is_shown():
    """Demonstrations are the forward solver's optimum under theta* (Opt-IRL's model of a demonstrator, no
    noise), on three short synthetic interactive drives; from its uniform start Opt-IRL's weights turn towards
    theta*. (Opt-IRL reads no sample set: TrainingData only needs their keys.)"""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_known_reward import forward_demonstrations

    from baselines.opt_irl import OptIRL, OptIRLConfig
    from irl.data.demonstrations import load_demonstrations
    from irl.learning.recovery import cosine_on_scales
    from irl.learning.sample_features import demo_features
    from irl.learning.trainer import TrainingData
    from roundabout_env.features import ID_FEATURES, fit_scales
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root

    demos = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "ID", progress=False).demos[:3]
    scales = fit_scales(demo_features(demos, ID_FEATURES))
    theta_star = np.array([1.0, 1.0, 1.0, 8.0, 1.0, 1.0])           # v_des dominates
    shown = forward_demonstrations(demos, ID_FEATURES, scales, theta_star, noise=0.0, seed=0)
    reward, history = OptIRL(OptIRLConfig()).fit(TrainingData.of(shown, {d.key: None for d in shown}, ID_FEATURES))
    start = cosine_on_scales(np.ones(6), scales, scales, theta_star)   # 0.64
    learned = cosine_on_scales(reward.theta_array, reward.scales_array, scales, theta_star)
    assert learned > start + 0.15 and learned > 0.8, (start, learned)
    assert history.info["best_gap"] < history.curves["gap"][0]
