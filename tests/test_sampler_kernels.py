"""The compiled filters of the sampler's last step and of the path search give the bits (or the flags) of the
numpy formulas they replaced, written out here as the reference."""
import numpy as np
import pytest

from irl.sampler.filter_kernels import clear_of_disks, first_of_equal_rows, near_pairs
from irl.sampler.paths import _clearance, racing_line
from irl.sampler.smoothing import SmoothPaths
from irl.sampler.speed import travelled, within_limits
from roundabout_env.kinematics import DT
from roundabout_env.reference import ReferencePath

rng = np.random.default_rng(3)


@pytest.mark.parametrize("layout", ["C", "F"])
def test_travelled_distance_equals_the_cumsum_formula(layout):
    v = np.asarray(np.where(rng.random((40, 90)) < 0.1, -0.0, rng.uniform(-0.1, 12, (40, 90))), order=layout)
    want = np.zeros_like(v)
    want[:, 1:] = np.cumsum(0.5 * (v[:, 1:] + v[:, :-1]) * DT, axis=1)
    got = travelled(v)
    assert np.array_equal(got, want) and got.strides == want.strides
    assert np.array_equal(np.signbit(got), np.signbit(want))


def _limits_reference(s, v, a, ok, curvature, ds, path, v_max, a_acc, a_dec, a_lat_max, tol):
    """The filter as it was: rows ``ok``, dips clipped, curvature interpolated, the limits widened and tested."""
    idx = np.nonzero(ok)[0]
    s, v, a, path = s[idx], v[idx], a[idx], path[idx]
    dips = ~(v >= -tol).all(1, keepdims=True)
    v = np.where(dips, v, np.maximum(v, 0.0))
    kap = SmoothPaths(ds, np.zeros(curvature.shape + (2,)), curvature, curvature, curvature).curvature_at(path[:, None], s)
    a_lat = v ** 2 * kap
    a_acc = max(a_acc, float(a[:, 0].max(initial=0.0)))
    a_dec = max(a_dec, float(-a[:, 0].min(initial=0.0)))
    v_max = max(v_max, float(v[:, 0].max(initial=0.0)))
    lat_lim = np.maximum(a_lat_max, np.abs(a_lat[:, 0]))
    lim = ((v >= 0.0).all(1) & (v <= v_max + 1e-9).all(1) & (a <= a_acc + 1e-9).all(1)
           & (a >= -a_dec - 1e-9).all(1) & (np.abs(a_lat) <= lat_lim[:, None] + 1e-9).all(1))
    out = np.zeros(len(ok), bool)
    out[idx] = lim
    return out


def test_within_limits_equals_the_numpy_filter():
    K, N, P, M = 3000, 60, 4, 80
    t = np.arange(N) * DT
    amp, phase = rng.uniform(0, 4.5, (K, 1)), rng.uniform(0, 6.3, (K, 1))
    a = np.asfortranarray(amp * np.sin(0.8 * t + phase))
    a[:, 0] = 0.4
    v = 6.0 + np.cumsum(a, 1) * DT + rng.choice([0.0, 0.0, 5.0, -6.0], (K, 1)) * (t / t[-1])
    v = np.asfortranarray(np.where(rng.random((K, N)) < 0.02, -rng.uniform(0, 0.1, (K, N)), v))   # dips
    v[:, 0] = 6.0
    s = travelled(np.maximum(v, 0.0))
    curvature = rng.uniform(-0.04, 0.04, (P, M))
    path, ok = rng.integers(0, P, K), rng.random(K) < 0.9
    args = (s, v, a, ok, curvature, 1.0, path, 12.3, 3.0, 5.0, 4.0)
    got, dips = within_limits(*args, 0.05)
    want = _limits_reference(*args, 0.05)
    assert np.array_equal(got, want) and 0.05 < want.mean() < 0.95
    assert np.array_equal(dips[ok], ~(v[ok] >= -0.05).all(1))


def test_first_of_equal_rows_equals_numpy_unique():
    base = np.round(rng.uniform(0, 50, (300, 8)), 3)
    rows = base[rng.integers(0, 300, 2000)]
    rows[rng.random(rows.shape) < 0.01] = -0.0
    rows[rng.random(rows.shape) < 0.01] = 0.0
    path = rng.integers(0, 3, 2000)
    _, first = np.unique(np.c_[path, rows], axis=0, return_index=True)
    r = rows + 0.0
    got = first_of_equal_rows(path.astype(np.int64), r, r.view(np.uint64))
    assert np.array_equal(np.nonzero(got)[0], np.sort(first))


def test_near_pairs_equal_the_distance_formula():
    ego = rng.uniform(0, 30, (200, 50, 2))
    t_idx, a_xy, reach = rng.integers(0, 50, 300), rng.uniform(0, 30, (300, 2)), rng.uniform(1, 4, 300)
    kk, ee = np.nonzero(((ego[:, t_idx] - a_xy) ** 2).sum(-1) < reach ** 2)
    got = near_pairs(ego, t_idx.astype(np.int64), a_xy, reach)
    assert np.array_equal(got[0], kk) and np.array_equal(got[1], ee) and len(kk) > 100


def test_clear_of_disks_equals_the_clearance_test():
    pts, centres, radii = rng.uniform(0, 20, (5000, 2)), rng.uniform(0, 20, (6, 2)), rng.uniform(0.5, 2.5, 6)
    assert np.array_equal(clear_of_disks(pts, centres, radii), _clearance(pts, centres, radii) > 0)


@pytest.mark.parametrize("d0", [0.0, -0.0, 0.7, -1.3])
def test_racing_line_equals_the_numpy_relaxation(d0):
    t = np.linspace(0, 2.5, 120)
    ref = ReferencePath(np.c_[20 * np.cos(t), 20 * np.sin(t)], np.full(120, 3.0), np.full(120, 3.0))
    s = np.arange(0, ref.length, 6.0)
    room_l, room_r = rng.uniform(-0.5, 2.0, len(s)), rng.uniform(-0.5, 2.0, len(s))
    p, h = ref.point(s)
    nrm = np.stack([-np.sin(h), np.cos(h)], -1)
    lo, hi = -np.maximum(room_r, 0.0), np.maximum(room_l, 0.0)
    d = np.clip(np.full(len(s), float(d0)), lo, hi)
    d[0] = d0
    for _ in range(300):
        q = p + nrm * d[:, None]
        lap = np.zeros_like(q)
        lap[1:-1] = 0.5 * (q[:-2] + q[2:]) - q[1:-1]
        d = np.clip(d + (lap * nrm).sum(1), lo, hi)
        d[0] = d0
    got = racing_line(ref, s, room_l, room_r, d0=d0)
    assert np.array_equal(got, d) and np.array_equal(np.signbit(got), np.signbit(d))


def test_pose_at_equals_the_positions_and_headings_of_at():
    P, M = 5, 80
    paths = SmoothPaths(1.0, rng.uniform(0, 1, (P, M, 2)), rng.uniform(0, 1, (P, M)), rng.uniform(0, 1, (P, M)),
                        np.zeros((P, M)))
    p, s = rng.integers(0, P, (40, 1)), rng.uniform(-5, 90, (40, 30))
    xy, h, _ = paths.at(p, s)
    got_xy, got_h = paths.pose_at(p, s)
    assert np.array_equal(got_xy, xy) and np.array_equal(got_h, h) and got_xy.strides == xy.strides


def test_band_search_equals_the_broadcast_contraction_backward_programme_and_walk():
    """The compiled search against the numpy forms it replaced: the (Kn-2, G, G, G) contraction, the backward
    programme over it, and the walks towards targets."""
    from irl.sampler.kernels import viable_pairs, walk
    Kn, G, thr, scale, w = 9, 13, 1.0, 3.0, 1 / 3
    nodes = np.stack([np.c_[np.full(G, 6.0 * k), np.linspace(-2, 2, G)] for k in range(Kn)]) + rng.normal(0, 0.3, (Kn, G, 2))
    f_unary = rng.uniform(0, 0.9, (Kn, G))
    pair_ok = rng.random((Kn - 1, G, G)) < 0.8
    lap = 2 * nodes[1:-1, None, :, None] - nodes[:-2, :, None, None] - nodes[2:, None, None, :]
    fc = w * (np.sqrt((lap ** 2).sum(-1)) / scale)
    viable = [None] * (Kn - 1)
    viable[Kn - 2] = pair_ok[Kn - 2] & (f_unary[Kn - 1][None, :] <= thr)
    for k in range(Kn - 3, -1, -1):
        viable[k] = pair_ok[k] & ((fc[k] + f_unary[k + 1][None, :, None] <= thr) & viable[k + 1][None]).any(2)
    got = viable_pairs(nodes, scale, w, pair_ok, f_unary, thr)
    assert np.array_equal(got, np.stack(viable)) and 0.05 < got.mean() < 0.95
    starts = [i for i in range(G) if viable[0][i].any()]
    assert starts
    for i0 in starts:
        target = rng.uniform(-2, 2, Kn)
        idx = [i0]
        cand = np.nonzero(viable[0][i0])[0]
        idx.append(int(cand[np.argmin(np.abs(np.linspace(-2, 2, G)[cand] - target[1]))]))
        for k in range(1, Kn - 1):
            a, b = idx[-2], idx[-1]
            cand = np.nonzero(viable[k][b] & (fc[k - 1][a, b] + f_unary[k, b] <= thr))[0]
            idx.append(int(cand[np.argmin(np.abs(np.linspace(-2, 2, G)[cand] - target[k + 1]))]))
        assert list(walk(got, nodes, scale, w, f_unary, np.linspace(-2, 2, G), thr, i0, target)) == idx


def test_disks_touch_equals_the_broadcast_disk_test():
    from irl.sampler.filter_kernels import disks_touch
    Q, E = 4000, 50
    exy, h = rng.uniform(0, 10, (Q, 2)), rng.uniform(-np.pi, np.pi, Q)
    e_off, a_disks, ee = np.array([-1.5, 0.0, 1.5]), rng.uniform(0, 10, (E, 3, 2)), rng.integers(0, E, Q)
    lim = rng.uniform(0.5, 2.0, Q) ** 2
    e_disks = exy[:, None] + e_off[None, :, None] * np.stack([np.cos(h), np.sin(h)], -1)[:, None]
    want = (((e_disks[:, :, None] - a_disks[ee][:, None]) ** 2).sum(-1) < lim[:, None, None]).any((1, 2))
    got = disks_touch(exy, np.cos(h), np.sin(h), e_off, a_disks, ee.astype(np.int64), lim)
    assert np.array_equal(got, want) and 0.05 < want.mean() < 0.95
