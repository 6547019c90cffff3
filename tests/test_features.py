"""Tests of roundabout_env.features against hand-computed values, brute force, finite differences and the numpy kinematics."""
from __future__ import annotations


import numpy as np
import pytest
import torch

from irl.data.demonstrations import Demonstration, Interaction
from roundabout_env.episode import Agents
from roundabout_env.features import (ID_FEATURES, NID_FEATURES, FeatureConfig, FeatureContext, fit_scales,
                          batch_kinematics, compute_features, feature_array, per_step_terms)
from roundabout_env.kinematics import DT, kinematics
from roundabout_env.reference import ReferencePath


def _times(n: int) -> np.ndarray:
    return np.arange(n) * DT


def _line(n: int, v0: float, acc: float = 0.0, heading: float = 0.3, start=(2.0, -1.0)) -> np.ndarray:
    t = _times(n)
    s = v0 * t + 0.5 * acc * t ** 2
    return np.asarray(start) + s[:, None] * np.array([np.cos(heading), np.sin(heading)])


def _curvy(rng: np.random.Generator, n: int, k: int | None = None) -> np.ndarray:
    """Smooth, moving trajectories (a bent path at 6-9 m/s) with a little position noise."""
    t = _times(n)
    shape = (n, 2) if k is None else (k, n, 2)
    base = np.stack([7.0 * t + 0.2 * t ** 2, 15.0 * np.sin(0.08 * t) + 0.3 * t], axis=-1)
    return base + rng.normal(0.0, 0.02, shape)


def _interaction_context(n: int, other_speed: float = 6.0, ego_s0: float = 40.0) -> FeatureContext:
    t = _times(n)
    other_xy = np.stack([30.0 - other_speed * t, 4.0 + 0.0 * t], axis=1)
    return FeatureContext(v_des=8.0, other_xy=other_xy, other_s=45.0 - other_speed * t, ego_s0=ego_s0)


# --- non-interactive features, hand-computed ------------------------------------------------------

def test_constant_speed_straight_line():
    xy = _line(40, v0=7.0)
    f = feature_array(xy, FeatureContext(v_des=10.0), NID_FEATURES)
    a_lon, j_lon, a_lat, v_des = f
    assert a_lon == pytest.approx(0.0, abs=1e-16)
    assert j_lon == pytest.approx(0.0, abs=1e-16)
    assert a_lat == pytest.approx(0.0, abs=1e-16)
    # the speed guard (eps = 1 mm/s) shifts |v| by eps^2 / (2|v|): 1e-8 relative at 7 m/s
    assert v_des == pytest.approx((7.0 - 10.0) ** 2, rel=1e-6)


def test_constant_acceleration():
    v0, acc, n = 5.0, 1.5, 50
    xy = _line(n, v0=v0, acc=acc, heading=-2.0)
    f = feature_array(xy, FeatureContext(v_des=8.0), NID_FEATURES)
    speed = v0 + acc * _times(n)
    # Savitzky-Golay of order 3 is exact on a quadratic, at the ends too ('interp' fits the end windows)
    assert f[0] == pytest.approx(acc ** 2, rel=1e-6)  # up to the speed guard, eps^2 / v^2
    assert f[1] == pytest.approx(0.0, abs=1e-12)
    assert f[2] == pytest.approx(0.0, abs=1e-12)
    assert f[3] == pytest.approx(np.mean((speed - 8.0) ** 2), rel=1e-6)


def test_circle_lateral_acceleration():
    r, v, n = 20.0, 5.0, 60
    theta = v * _times(n) / r
    xy = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)  # counter-clockwise: a_lat > 0
    kin = batch_kinematics(xy)
    a_lat = kin.a_lat[0].numpy()
    expected = v ** 2 / r
    # a circle is not a cubic: interior errors are O((angle per window)^2), the fitted end windows ~5x worse
    assert np.abs(a_lat[5:-5] / expected - 1).max() < 5e-3
    assert np.abs(a_lat / expected - 1).max() < 2e-2
    assert np.abs(kin.a_lon[0].numpy()).max() < 0.01 * expected
    f_lat = feature_array(xy, FeatureContext(v_des=v), ["a_lat"])[0]
    assert f_lat == pytest.approx(expected ** 2, rel=5e-3)
    # clockwise flips the sign of a_lat, not the feature
    kin_cw = batch_kinematics(xy * np.array([1.0, -1.0]))
    np.testing.assert_allclose(kin_cw.a_lat[0].numpy(), -a_lat, rtol=1e-12, atol=1e-12)


def test_agrees_with_numpy_kinematics():
    rng = np.random.default_rng(1)
    for n in (2, 7, 12, 80):  # 2: finite differences, 7: shrunk window, else window 11
        xy = _curvy(rng, n)
        ref = kinematics(xy)
        kin = batch_kinematics(xy)
        np.testing.assert_allclose(kin.vel[0].numpy(), ref.vel, rtol=0, atol=1e-10)
        np.testing.assert_allclose(kin.acc[0].numpy(), ref.acc, rtol=0, atol=1e-10)
        # the smooth speed guard differs from max(|v|, eps) by eps^2 / (2 |v|) ~ 1e-7 at 7 m/s
        np.testing.assert_allclose(kin.speed[0].numpy(), ref.speed, rtol=1e-6)
        np.testing.assert_allclose(kin.a_lon[0].numpy(), ref.a_lon, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(kin.a_lat[0].numpy(), ref.a_lat, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(kin.j_lon[0].numpy(), ref.j_lon, rtol=1e-6, atol=1e-6)
        f = feature_array(xy, FeatureContext(v_des=8.0), NID_FEATURES)
        expected = [np.mean(ref.a_lon ** 2), np.mean(ref.j_lon ** 2), np.mean(ref.a_lat ** 2),
                    np.mean((ref.speed - 8.0) ** 2)]
        np.testing.assert_allclose(f, expected, rtol=1e-5)


def test_stop_and_wait_agrees_where_moving():
    # decelerate at 2 m/s^2 from 6 m/s to a stop at t = 3 s, then wait (mm noise, as recorded)
    rng = np.random.default_rng(8)
    t = _times(60)
    s = np.where(t < 3.0, 6.0 * t - t ** 2, 9.0)
    xy = np.stack([s, 0.5 * s], axis=1) + rng.normal(0.0, 5e-4, (60, 2))
    ref, kin = kinematics(xy), batch_kinematics(xy)
    moving = ref.speed > 0.05  # below a few mm/s the guards differ (max(|v|, eps) vs sqrt(|v|^2 + eps^2))
    assert 10 < moving.sum() < 50
    np.testing.assert_allclose(kin.a_lon[0].numpy()[moving], ref.a_lon[moving], rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(kin.speed[0].numpy(), ref.speed, rtol=1e-3, atol=1e-3)
    # at standstill the direction of v is noise; the two guards still agree to a few mm/s^2
    np.testing.assert_allclose(kin.a_lon[0].numpy(), ref.a_lon, rtol=0, atol=0.02)


# --- interaction features -------------------------------------------------------------------------

def test_fut_dist_head_on_close_and_far():
    n = 11
    t = _times(n)
    ego = np.stack([10.0 * t, 0.0 * t], axis=1)
    # 20 m apart closing at 20 m/s: they meet within tau_p = 1 s from every t of the horizon
    near = FeatureContext(v_des=10.0, other_xy=np.stack([20.0 - 10.0 * t, 0.0 * t], axis=1))
    steps = per_step_terms(ego, near, ["fut_dist"])[:, 0].numpy()
    np.testing.assert_allclose(steps, 1.0, rtol=0, atol=1e-9)  # d = 0: the smooth length is exact there
    assert feature_array(ego, near, ["fut_dist"])[0] > 0.99
    far = FeatureContext(v_des=10.0, other_xy=np.stack([500.0 - 10.0 * t, 0.0 * t], axis=1))
    assert feature_array(ego, far, ["fut_dist"])[0] < 1e-100
    # parallel at 3 m, same velocity: the distance is 3 m throughout, exp(-3/scale)
    side = FeatureContext(v_des=10.0, other_xy=ego + np.array([0.0, 3.0]))
    for scale in (1.0, 25.0):
        f = feature_array(ego, side, ["fut_dist"], FeatureConfig(dist_scale=scale))[0]
        assert f == pytest.approx(np.exp(-9.0 / np.sqrt(9.0 + 1e-6) / scale), rel=1e-12)


def test_fut_dist_closed_form_matches_brute_force():
    rng = np.random.default_rng(2)
    n, tau_p = 30, 1.0
    xy = _curvy(rng, n, k=4)
    t = _times(n)
    ctx = FeatureContext(v_des=8.0, other_xy=np.stack([25.0 - 5.0 * t, 3.0 + 1.0 * t], axis=1))
    cfg = FeatureConfig(dist_scale=5.0)
    got = per_step_terms(xy, ctx, ["fut_dist"], cfg)[..., 0].numpy()
    other = kinematics(ctx.other_xy)
    taus = np.linspace(0.0, tau_p, 20001)
    for k in range(len(xy)):
        ego = kinematics(xy[k])
        dp = xy[k] - ctx.other_xy
        dv = ego.vel - other.vel
        d = np.linalg.norm(dp[:, None, :] + dv[:, None, :] * taus[None, :, None], axis=-1).min(axis=1)
        assert d.min() > 0.1  # keep away from the 1 mm collision guard
        np.testing.assert_allclose(got[k], np.exp(-d / 5.0), rtol=1e-6)


def test_fut_int_dist_closed_form_matches_brute_force():
    rng = np.random.default_rng(3)
    n, tau_p = 40, 1.0
    xy = _curvy(rng, n, k=3)
    # ego_s0 chosen so that both sign changes (gap 0) and one-signed gaps occur along the horizon
    for ego_s0 in (30.0, 45.0, 60.0):
        ctx = _interaction_context(n, other_speed=6.0, ego_s0=ego_s0)
        got = per_step_terms(xy, ctx, ["fut_int_dist"])[..., 0].numpy()
        speed_o = kinematics(ctx.other_xy).speed
        taus = np.linspace(0.0, tau_p, 20001)
        for k in range(len(xy)):
            driven = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy[k], axis=0), axis=1))]
            s_e = ego_s0 - driven
            speed_e = kinematics(xy[k]).speed
            g = (s_e - ctx.other_s)[:, None] - (speed_e - speed_o)[:, None] * taus[None, :]
            gap = np.abs(g).min(axis=1)
            np.testing.assert_allclose(got[k], np.exp(-gap), rtol=1e-5, atol=1e-6)


def test_fut_int_dist_hand_values():
    n = 11
    t = _times(n)
    ego = np.stack([10.0 * t, 0.0 * t], axis=1)           # 10 m/s, s_e = 20 - 10 t
    other = np.stack([0.0 * t, 50.0 - 10.0 * t], axis=1)   # 10 m/s as well
    # same speed, s_o = s_e + 3: the gap is 3 m at every t and tau
    ctx = FeatureContext(v_des=10.0, other_xy=other, other_s=23.0 - 10.0 * t, ego_s0=20.0)
    cfg = FeatureConfig(int_dist_scale=1.25)
    steps = per_step_terms(ego, ctx, ["fut_int_dist"], cfg)[:, 0].numpy()
    np.testing.assert_allclose(steps, np.exp(-3.0 / 1.25), rtol=1e-5)
    # other standing 5 m from the point, ego arriving at 10 m/s from 20 m: gap(t) = 15 - 10 t - 10 tau
    still = FeatureContext(v_des=10.0, other_xy=np.zeros((n, 2)), other_s=np.full(n, 5.0), ego_s0=20.0)
    steps = per_step_terms(ego, still, ["fut_int_dist"])[:, 0].numpy()
    expected = np.exp(-np.clip(15.0 - 10.0 * t - 10.0, 0.0, None))
    np.testing.assert_allclose(steps, expected, rtol=1e-4, atol=1e-6)


# --- autograd ----------------------------------------------------------------------------------------

def _small_case(n: int = 14, k: int = 2):
    rng = np.random.default_rng(4)
    xy = torch.tensor(_curvy(rng, n, k=k), dtype=torch.float64, requires_grad=True)
    ctx = _interaction_context(n, other_speed=6.0, ego_s0=48.0)  # ds = 3 - t m: within reach of tau_p
    cfg = FeatureConfig(dist_scale=25.0, int_dist_scale=1.25)  # non-negligible interaction terms
    return xy, ctx, cfg


def test_gradcheck_all_features():
    xy, ctx, cfg = _small_case()
    f = compute_features(xy, ctx, ID_FEATURES, cfg)
    assert f.requires_grad and (f.detach().numpy() > 1e-6).all()
    assert torch.autograd.gradcheck(lambda x: compute_features(x, ctx, ID_FEATURES, cfg), (xy,),
                                    eps=1e-6, atol=1e-5, rtol=1e-4)


def test_hessian_of_linear_reward():
    xy, ctx, cfg = _small_case(n=12, k=1)
    theta = torch.tensor([-1.0, -0.5, -2.0, -0.1, -3.0, -1.0], dtype=torch.float64)
    x0 = xy.detach()[0]

    def reward(x):
        return theta @ compute_features(x, ctx, ID_FEATURES, cfg)

    hess = torch.autograd.functional.hessian(reward, x0)
    assert hess.shape == (12, 2, 12, 2)
    h = hess.reshape(24, 24)
    assert torch.isfinite(h).all()
    torch.testing.assert_close(h, h.T, rtol=1e-8, atol=1e-8)
    # one column against central differences of the gradient
    grad = lambda x: torch.autograd.functional.jacobian(reward, x).reshape(-1)  # noqa: E731
    e = torch.zeros_like(x0)
    e[5, 1] = 1e-5
    fd = (grad(x0 + e) - grad(x0 - e)) / 2e-5
    torch.testing.assert_close(h[:, 11], fd, rtol=1e-4, atol=1e-4)


def test_gradients_finite_at_standstill():
    n = 15
    xy = torch.zeros((1, n, 2), dtype=torch.float64, requires_grad=True)  # a vehicle waiting at the entry
    t = _times(n)
    ctx = FeatureContext(v_des=8.0, other_xy=np.stack([-10.0 + 6.0 * t, 0.0 * t], axis=1),
                         other_s=np.full(n, 3.0), ego_s0=3.0)
    f = compute_features(xy, ctx, ID_FEATURES)
    (g,) = torch.autograd.grad(f.sum(), xy)
    assert torch.isfinite(f).all() and torch.isfinite(g).all()
    h = torch.autograd.functional.hessian(lambda x: compute_features(x, ctx, ID_FEATURES).sum(), xy.detach()[0])
    assert torch.isfinite(h).all()


# --- batching, shapes, per-step terms -------------------------------------------------------------

def test_batch_equals_stacked_singles():
    rng = np.random.default_rng(5)
    n = 25
    xy = _curvy(rng, n, k=5)
    ctx = _interaction_context(n, ego_s0=30.0)
    batch = feature_array(xy, ctx, ID_FEATURES)
    singles = np.stack([feature_array(x, ctx, ID_FEATURES) for x in xy])
    assert batch.shape == (5, 6) and singles.shape == (5, 6)
    np.testing.assert_allclose(batch, singles, rtol=1e-13, atol=1e-15)


def test_per_step_terms_average_to_features():
    rng = np.random.default_rng(6)
    n = 33
    xy = _curvy(rng, n, k=3)
    ctx = _interaction_context(n, ego_s0=30.0)
    terms = per_step_terms(xy, ctx, ID_FEATURES)
    assert terms.shape == (3, n, 6)
    torch.testing.assert_close(terms.mean(dim=1), compute_features(xy, ctx, ID_FEATURES), rtol=1e-13, atol=0)
    assert per_step_terms(xy[0], ctx, ID_FEATURES).shape == (n, 6)
    # j_lon: nothing at step 0, the N-1 squared jerks scaled so the mean over N is their mean
    j = kinematics(xy[0]).j_lon
    j_col = terms[0, :, ID_FEATURES.index("j_lon")].numpy()
    assert j_col[0] == 0.0
    np.testing.assert_allclose(j_col[1:], j ** 2 * n / (n - 1), rtol=1e-5)
    np.testing.assert_allclose(feature_array(xy[0], ctx, ["j_lon"])[0], np.mean(j ** 2), rtol=1e-5)


def test_inputs_names_order_and_dtypes():
    rng = np.random.default_rng(7)
    xy = _curvy(rng, 20, k=2)
    xy.setflags(write=False)
    before = xy.copy()
    ctx = _interaction_context(20)
    f_np = feature_array(xy, ctx, ID_FEATURES)
    np.testing.assert_array_equal(xy, before)
    f32 = compute_features(torch.tensor(xy, dtype=torch.float32), ctx, ID_FEATURES)
    assert f32.dtype == torch.float64
    np.testing.assert_allclose(f32.numpy(), f_np, rtol=1e-4)
    # any subset, in the order asked
    sub = feature_array(xy, ctx, ["fut_dist", "a_lon"])
    np.testing.assert_allclose(sub, f_np[:, [4, 0]], rtol=1e-14)
    single = compute_features(xy[0], ctx, NID_FEATURES)
    assert single.shape == (4,) and not single.requires_grad


def test_errors_name_the_problem():
    xy = _line(20, v0=5.0)
    with pytest.raises(ValueError, match="unknown feature 'speed'"):
        compute_features(xy, FeatureContext(v_des=8.0), ["speed"])
    with pytest.raises(ValueError, match="other_xy"):
        compute_features(xy, FeatureContext(v_des=8.0), ID_FEATURES)
    partial = FeatureContext(v_des=8.0, other_xy=xy + 3.0, other_s=np.zeros(20))
    feature_array(xy, partial, ["fut_dist"])  # fut_dist needs only other_xy
    with pytest.raises(ValueError, match="ego_s0"):
        compute_features(xy, partial, ["fut_int_dist"])
    with pytest.raises(ValueError, match="other_xy has 20 frames but the trajectories have N = 19"):
        compute_features(xy[:19], partial, ["fut_dist"])
    with pytest.raises(ValueError, match=r"\(K, N, 2\)"):
        compute_features(np.zeros((3, 20, 3)), FeatureContext(v_des=8.0), NID_FEATURES)
    with pytest.raises(ValueError, match="other_s has 19"):
        FeatureContext(v_des=8.0, other_xy=xy, other_s=np.zeros(19))
    with pytest.raises(ValueError, match="dist_scale"):
        FeatureConfig(dist_scale=0.0)


def test_context_of_demonstration():
    n = 20
    xy = _line(n, v0=6.0)
    ref = ReferencePath(xy=_line(50, v0=10.0), left_width=np.full(50, 2.0), right_width=np.full(50, 2.0))
    agents = Agents(ids=np.zeros(0, int), xy=np.zeros((0, n, 2)), heading=np.zeros((0, n)),
                    speed=np.zeros((0, n)), length=np.zeros(0), width=np.zeros(0), valid=np.zeros((0, n), bool))
    common = dict(scenario="synthetic", file_index=0, track_id=1, frames=np.arange(n), xy=xy, length=4.5,
                  width=1.8, route=("W", "E"), lanelets=(1, 2), reference=ref, v_des=8.3, agents=agents)
    nid = Demonstration(key="synthetic/000/1", kind="NID", **common)
    ctx = FeatureContext.of(nid)
    assert ctx.v_des == 8.3 and ctx.other_xy is None and ctx.other_s is None and ctx.ego_s0 is None
    inter = Interaction(other_id=2, other_xy=xy[::-1].copy(), other_length=4.0, other_width=1.8,
                        conflict_xy=np.array([5.0, 1.0]), ego_s0=12.0, other_s=np.linspace(20, 1, n), ego_first=True)
    idd = Demonstration(key="synthetic/000/1-2", kind="ID", interaction=inter, **common)
    ctx = FeatureContext.of(idd)
    assert ctx.ego_s0 == 12.0
    np.testing.assert_array_equal(ctx.other_xy, inter.other_xy)
    np.testing.assert_array_equal(ctx.other_s, inter.other_s)
    assert feature_array(idd.xy, ctx, ID_FEATURES).shape == (6,)


# --- normalisation --------------------------------------------------------------------------------

def test_fit_scales_is_the_maximum_magnitude_over_demonstrations():
    m = np.array([[1.0, 0.0, -2.0], [3.0, 0.0, 0.5]])
    np.testing.assert_array_equal(fit_scales(m), [3.0, 1.0, 2.0])  # an all-zero column keeps scale 1
    np.testing.assert_array_equal(fit_scales(np.stack([m, m / 2])), [3.0, 1.0, 2.0])   # (..., F) reduce alike
    np.testing.assert_array_equal(fit_scales(torch.tensor(m)), [3.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="empty"):
        fit_scales(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        fit_scales(np.full((2, 3), np.nan))
