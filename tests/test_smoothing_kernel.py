"""The compiled pure-pursuit step and ``np.interp`` equivalent give the bits of the numpy formulas they
replaced (written out here as the reference), on a winding reference with knots that repeat."""
import numpy as np
import pytest

from irl.sampler.config import SmoothingConfig
from irl.sampler.paths import PathSet
from irl.sampler.smoothing import smooth_paths
from roundabout_env.kernels import interp_many
from roundabout_env.reference import ReferencePath

rng = np.random.default_rng(11)


def test_interp_equals_numpy_with_repeated_knots_ends_and_nan():
    for _ in range(50):
        n = int(rng.integers(2, 60))
        xp = np.cumsum(rng.uniform(0, 2, n) * (rng.uniform(size=n) > 0.2))    # some knots repeat
        fp = rng.normal(0, 10, n)
        fp[rng.uniform(size=n) < 0.05] = np.inf                               # the NaN fallbacks
        x = np.r_[rng.uniform(xp[0] - 3, xp[-1] + 3, 500), xp, np.nan]
        got, want = interp_many(x, xp, fp), np.interp(x, xp, fp)
        assert np.array_equal(got, want, equal_nan=True)


def numpy_smooth_paths(ref, paths, xy0, heading0, v_des, length, cfg):
    """The time loop of smooth_paths as numpy formulas (before it was compiled)."""
    P = len(paths.d)
    M = int(np.ceil(length / cfg.step)) + 1
    kmax = np.tan(cfg.max_steer) / cfg.wheelbase
    v_nom = np.minimum(v_des, np.sqrt(cfg.nominal_a_lat / np.maximum(np.abs(ref.curvature), 1e-6)))
    look = cfg.lookahead_min + cfg.lookahead_gain * v_nom
    x, y, yaw = np.full(P, float(xy0[0])), np.full(P, float(xy0[1])), np.full(P, float(heading0))
    s_est = np.full(P, float(paths.s[0]))
    xy, hd, kap, sr = np.empty((P, M, 2)), np.empty((P, M)), np.empty((P, M)), np.empty((P, M))
    rows = np.arange(P)
    s_k0, dk, nk = paths.s[0], paths.s[1] - paths.s[0], len(paths.s)
    for m in range(M):
        p_ref, h_ref = ref.point(s_est)
        s_est = s_est + (x - p_ref[:, 0]) * np.cos(h_ref) + (y - p_ref[:, 1]) * np.sin(h_ref)
        st = s_est + np.interp(s_est, ref.s, look)
        f = np.clip((st - s_k0) / dk, 0.0, nk - 1.0)
        i = np.minimum(f.astype(np.int64), nk - 2)
        u = f - i
        dt_ = paths.d[rows, i] * (1 - u) + paths.d[rows, i + 1] * u
        tgt = ref.frenet_point(st, dt_)
        ang = np.arctan2(tgt[:, 1] - y, tgt[:, 0] - x) - yaw
        ang = (ang + np.pi) % (2 * np.pi) - np.pi
        ld = np.maximum(np.hypot(tgt[:, 0] - x, tgt[:, 1] - y), 1e-3)
        k = np.clip(2 * np.sin(ang) / ld, -kmax, kmax)
        xy[:, m, 0], xy[:, m, 1], hd[:, m], kap[:, m], sr[:, m] = x, y, yaw, k, s_est
        mid = yaw + 0.5 * k * cfg.step
        x = x + cfg.step * np.cos(mid)
        y = y + cfg.step * np.sin(mid)
        yaw = yaw + k * cfg.step
    kap[:, 1:-1] = 0.25 * kap[:, :-2] + 0.5 * kap[:, 1:-1] + 0.25 * kap[:, 2:]
    return xy, hd, kap, sr


@pytest.mark.parametrize("tight", [False, True])
def test_smooth_paths_equal_the_numpy_loop(tight):
    t = np.linspace(0, 4, 120)
    ref = ReferencePath(np.c_[25 * np.cos(t) + 0.3 * t ** 2, 25 * np.sin(t)] + rng.normal(0, 0.02, (120, 2)),
                        np.full(120, 3.0), np.full(120, 3.0))
    knots = np.arange(2.0, 80.0, 6.0)
    paths = PathSet(knots, rng.uniform(-2.5, 2.5, (17, len(knots))), np.inf)
    cfg = SmoothingConfig()
    if tight:
        cfg = SmoothingConfig(lookahead_min=cfg.tight_lookahead_min, lookahead_gain=cfg.tight_lookahead_gain)
    xy0, h0 = ref.frenet_point(2.0, 0.8), float(ref.heading[3]) + 0.2     # off the path, turned away
    got = smooth_paths(ref, paths, xy0, h0, 9.0, 120.0, cfg)             # beyond the reference's end
    want = numpy_smooth_paths(ref, paths, xy0, h0, 9.0, 120.0, cfg)
    for g, w in zip((got.xy, got.heading, got.curvature, got.s_ref), want):
        assert g.flags.c_contiguous and np.array_equal(g, w)
