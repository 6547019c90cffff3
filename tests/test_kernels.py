"""The compiled kernels give the bits of the numpy formulas they replaced (written out here as the reference),
including the memory layout later reductions depend on."""
import numpy as np
import pytest

from irl.sampler.config import SpeedConfig
from irl.sampler.smoothing import SmoothPaths
from irl.sampler.speed import Leaders, hermite_profiles, knot_times, suggested_profiles
from roundabout_env.features import FeatureConfig, batch_kinematics
from roundabout_env.kinematics import DT
from roundabout_env.reference import ReferencePath

rng = np.random.default_rng(7)


def test_projection_equals_the_all_segments_formula():
    t = np.linspace(0, 3, 150)
    ref = ReferencePath(np.c_[30 * np.cos(t), 30 * np.sin(t)] + rng.normal(0, 0.01, (150, 2)),
                        np.full(150, 2.0), np.full(150, 2.0))
    pts = np.r_[rng.uniform(-40, 40, (3000, 2)), ref.xy[:20]]       # on the line too (d = 0, ties)
    a, ab = ref.xy[:-1], ref.xy[1:] - ref.xy[:-1]
    L2 = np.maximum((ab ** 2).sum(1), 1e-12)
    p = pts[:, None, :]
    u = np.clip(((p - a) * ab).sum(-1) / L2, 0.0, 1.0)
    dist2 = ((p - (a + u[..., None] * ab)) ** 2).sum(-1)
    j = dist2.argmin(1)
    rows = np.arange(len(j))
    s_want = ref.s[j] + u[rows, j] * np.sqrt(L2[j])
    cross = ab[j, 0] * (pts[:, 1] - a[j, 1]) - ab[j, 1] * (pts[:, 0] - a[j, 0])
    s, d = ref.project(pts.reshape(20, -1, 2))
    assert s.shape == (20, len(pts) // 20)
    assert np.array_equal(s.ravel(), s_want) and np.array_equal(d.ravel(), np.sign(cross) * np.sqrt(dist2[rows, j]))


def test_closest_lanes_equal_the_all_segments_formula():
    """The road network's closest-segment search (with and without the heading term) against its numpy form."""
    from test_env import toy_map
    from roundabout_env.env.road import MapRoadNetwork
    net = MapRoadNetwork(toy_map())
    pts = np.r_[rng.uniform(-70, 30, (2000, 2)), net._a[:30]]     # on the centrelines too (ties)
    heading = rng.uniform(-4, 4, len(pts))
    q = pts[:, None, :]
    u = np.clip(((q - net._a) * net._ab).sum(-1) / net._len2, 0.0, 1.0)
    d = np.sqrt(((net._a + u[..., None] * net._ab - q) ** 2).sum(-1))
    dh = np.abs((heading[:, None] - net._heading + np.pi) % (2 * np.pi) - np.pi)
    assert np.array_equal(net._closest_segments(pts, None), d.argmin(1))
    assert np.array_equal(net._closest_segments(pts, heading), (d + net.HEADING_WEIGHT * dh).argmin(1))


@pytest.mark.parametrize("n", [2, 26, 181])
def test_hermite_equals_the_numpy_formula_and_layout(n):
    kt = knot_times(n, 2.5)
    kv, ka = rng.uniform(0, 10, (300, len(kt))), rng.uniform(-2, 2, (300, len(kt)))
    t = np.arange(n) * DT
    j = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
    T = kt[j + 1] - kt[j]
    u = (t - kt[j]) / T
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
    v0, v1, a0, a1 = kv[:, j], kv[:, j + 1], ka[:, j], ka[:, j + 1]
    v_want = h00 * v0 + h10 * T * a0 + h01 * v1 + h11 * T * a1
    a_want = (d00 * v0 + d10 * T * a0 + d01 * v1 + d11 * T * a1) / T
    v, a = hermite_profiles(kt, kv, ka, n)
    assert np.array_equal(v, v_want) and np.array_equal(a, a_want)
    assert v.strides == v_want.strides and np.array_equal(v[:, 1:].sum(1), v_want[:, 1:].sum(1))


def _forward_reference(envelope, ds, env_row, path, a_acc, v0, n, a_dec_max, stop_s, release, a_stop, leaders,
                       ego_half_length, cfg):
    S, M = len(env_row), envelope.shape[1]
    s, v = np.zeros((S, n)), np.zeros((S, n))
    v[:, 0] = v0
    si, vi = np.zeros(S), np.full(S, float(v0))
    for t in range(n - 1):
        f = np.clip(si / ds, 0, M - 1.0)
        j = np.minimum(f.astype(np.int64), M - 2)
        u = f - j
        target = envelope[env_row, j] * (1 - u) + envelope[env_row, j + 1] * u
        v_stop = np.sqrt(2.0 * a_stop * np.maximum(stop_s - si, 0.0))
        target = np.where(t < release, np.minimum(target, v_stop), target)
        if leaders is not None:
            ls = leaders.s[path, :, t]
            gap = ls - si[:, None] - ego_half_length - leaders.half_length[None] - cfg.follow_gap
            v_f = np.sqrt(np.maximum(2.0 * cfg.follow_decel * np.maximum(gap, 0.0)
                                     + np.where(gap > 0, leaders.speed[None, :, t] ** 2, 0.0), 0.0))
            target = np.minimum(target, np.where(ls > si[:, None], v_f, np.inf).min(1))
        vn = np.clip(target, np.maximum(vi - a_dec_max * DT, 0.0), vi + a_acc * DT)
        si = si + 0.5 * (vi + vn) * DT
        vi = vn
        s[:, t + 1], v[:, t + 1] = si, vi
    return s, v


@pytest.mark.parametrize("with_leaders", [True, False])
def test_suggested_profiles_equal_the_numpy_time_loop(with_leaders):
    n, M, P, S, A = 120, 150, 4, 200, 3
    env = rng.uniform(2, 12, (20, M))
    args = (env, 1.0, rng.integers(0, 20, S), rng.integers(0, P, S), rng.choice([0.8, 1.6], S), 5.0, n, 5.0,
            np.where(rng.random(S) < 0.5, np.inf, rng.uniform(5, 60, S)), rng.integers(0, n, S),
            rng.choice([0.7, 1.2, 1.5], S))
    leaders = (Leaders(np.where(rng.random((P, A, n)) < 0.3, np.nan, rng.uniform(0, 100, (P, A, n))),
                       rng.uniform(0, 8, (A, n)), np.full(A, 2.3)) if with_leaders else None)
    got = suggested_profiles(*args, leaders, 2.2, SpeedConfig())
    want = _forward_reference(*args, leaders, 2.2, SpeedConfig())
    assert all(np.array_equal(g, w) for g, w in zip(got, want))


def test_path_interpolation_equals_the_gather_formula():
    P, M = 5, 80
    paths = SmoothPaths(1.0, rng.uniform(0, 1, (P, M, 2)), rng.uniform(0, 1, (P, M)), rng.uniform(0, 1, (P, M)),
                        np.zeros((P, M)))
    p, s = rng.integers(0, P, (40, 1)), rng.uniform(-5, 90, (40, 30))
    f = np.clip(s / paths.ds, 0.0, M - 1.0)
    i = np.minimum(f.astype(np.int64), M - 2)
    w, flat = (f - i).ravel(), (p * M + i).ravel()
    lerp = lambda a: (a.take(flat) * (1 - w) + a.take(flat + 1) * w).reshape(s.shape)   # noqa: E731
    xy, h, k = paths.at(p, s)
    assert np.array_equal(xy, np.stack([lerp(paths.xy[..., 0].ravel()), lerp(paths.xy[..., 1].ravel())], -1))
    assert np.array_equal(h, lerp(paths.heading.ravel())) and np.array_equal(k, lerp(paths.curvature.ravel()))


def test_kinematics_without_strided_sums_keep_their_bits_and_gradients():
    import torch
    xy = torch.as_tensor(np.cumsum(rng.normal(0.5, 0.05, (30, 60, 2)), 1), dtype=torch.float64).requires_grad_()
    kin = batch_kinematics(xy)
    assert kin.speed.dtype == torch.float64
    v, acc = kin.vel, kin.acc
    root = torch.sqrt((v * v).sum(-1) + FeatureConfig().speed_eps ** 2)
    assert torch.equal(kin.speed, (v * v).sum(-1) / root) and torch.equal(kin.a_lon, (v * acc).sum(-1) / root)
    kin.a_lon.sum().backward()
    assert xy.grad is not None and torch.isfinite(xy.grad).all()


def test_viterbi_equals_the_numpy_recursion():
    """The matcher's compiled Viterbi against the numpy recursion it replaced, with ties (integer costs) and
    tracks of different lengths."""
    from roundabout_env.kernels import viterbi_paths
    T, B, L, P = 60, 7, 9, 4
    E = rng.integers(0, 6, (T, B, L)).astype(float)
    lengths = np.array([60, 1, 2, 17, 60, 33, 5])
    pred = rng.integers(0, L, (L, P))
    step = np.where(rng.random((L, P)) < 0.3, np.inf, rng.integers(1, 4, (L, P)).astype(float))
    ar, rows = np.broadcast_to(np.arange(L), (B, L)), np.arange(L)
    cost, back = E[0].copy(), np.empty((T, B, L), np.int64)
    back[0] = ar
    for t in range(1, T):
        cand = cost[:, pred] + step
        k = cand.argmin(2)
        val = np.take_along_axis(cand, k[..., None], 2)[..., 0]
        better = val < cost
        best, src = np.where(better, val, cost), np.where(better, pred[rows, k], ar)
        jump = cost.min(1, keepdims=True) + 7.0
        better = jump < best
        best, src = np.where(better, jump, best), np.where(better, cost.argmin(1)[:, None], src)
        active = (t < lengths)[:, None]
        back[t], cost = np.where(active, src, ar), np.where(active, best + E[t], cost)
    state, want = cost.argmin(1), np.empty((T, B), np.int64)
    for t in range(T - 1, -1, -1):
        want[t], state = state, back[t, np.arange(B), state]
    assert np.array_equal(viterbi_paths(E, lengths, pred, step, 7.0), want)
