"""The numpy batch path applies the Savitzky-Golay operators in banded form (``savgol_bands`` and the
``banded_kinematics`` kernel): the same non-zero products as the dense (2M, N) @ (N, 2K) product, added in
another order, so equal to the dense result within rounding (1e-12 relative), and bit for bit the numpy
formulas for speed, a_lon and a_lat on its velocities."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from roundabout_env.features import (ID_FEATURES, NID_FEATURES, FeatureConfig, FeatureContext, _kinematics,
                                     feature_array)
from roundabout_env.kernels import banded_kinematics
from roundabout_env.kinematics import DT, SG_WINDOW, along_across, savgol_bands, savgol_operators

RTOL = 1e-12
# Derived quantities compared relative to their largest value: at map coordinates (1000 m from the origin) the
# products' rounding is relative to 1000 m, not to the tracks' extent, and a_lon, a_lat and j_lon are
# differences of them (measured: up to 2e-11 at map coordinates, 9e-13 centred, for either summation order).
TOL = {"centred": 1e-12, "map": 1e-10}
SIZES = [2, 3, 4, 5, 8, 10, SG_WINDOW, 12, 23, 97, 190]   # shorter than the window, the window, longer


def _roundabout(n: int, k: int, seed: int = 0) -> np.ndarray:
    """(k, n, 2) real-looking tracks: around a 25 m circle at 0-9 m/s, some stopping (standstill at the
    yield line), positions rounded to 1 mm as in the recordings."""
    rng = np.random.default_rng([n, k, seed])
    t = np.arange(n) * DT
    v0 = rng.uniform(0.0, 9.0, (k, 1))
    brake = rng.uniform(0.0, 3.0, (k, 1))
    s = np.maximum.accumulate(np.maximum(v0 * t - 0.5 * brake * t ** 2, 0.0), axis=1)
    s[: k // 4] = s[: k // 4, :1]                          # a quarter stand still throughout
    phi = rng.uniform(0, 2 * np.pi, (k, 1)) + s / 25.0
    xy = np.stack([1000.0 + 25.0 * np.cos(phi), 990.0 + 25.0 * np.sin(phi)], axis=-1)
    return np.round(xy + rng.normal(0.0, 0.003, xy.shape), 3)


def _context(n: int) -> FeatureContext:
    t = np.arange(n) * DT
    other = np.stack([1000.0 + 25.0 * np.cos(2 - 0.3 * t), 990.0 + 25.0 * np.sin(2 - 0.3 * t)], axis=1)
    return FeatureContext(v_des=8.0, other_xy=other, other_s=40.0 - 7.5 * t, ego_s0=35.0)


def _close(got: np.ndarray, want: np.ndarray, scale: np.ndarray) -> None:
    """|got - want| within RTOL of ``scale``, the sum of the magnitudes of the products (the size of the
    rounding of either order of summation)."""
    assert got.shape == want.shape
    err = np.abs(got - want)
    assert np.all(err <= RTOL * scale), f"max error / scale {np.max(err / np.maximum(scale, 1e-300)):.3g}"


@pytest.mark.parametrize("n", SIZES)
def test_bands_are_the_operator_rows(n):
    """Scattered back into (n, n), the band of every lo is exactly S1[lo:] and S2[lo:]."""
    _, s1, s2 = savgol_operators(n)
    for lo in sorted({0, 1, n // 2, n - 1}):
        start, band = savgol_bands(n, lo)
        assert band.shape == (2, n - lo, min(SG_WINDOW, n if n % 2 else n - 1) if n > 2 else 2)
        dense = np.zeros((2, n - lo, n))
        rows = np.arange(n - lo)[:, None]
        dense[:, rows, start[:, None] + np.arange(band.shape[2])] = band
        assert np.array_equal(dense[0], s1[lo:]) and np.array_equal(dense[1], s2[lo:])


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("tracks", ["random", "roundabout"])
def test_banded_kinematics_equal_the_dense_product(n, tracks):
    k = 37
    xy = np.random.default_rng(n).normal(0.0, 50.0, (k, n, 2)) if tracks == "random" else _roundabout(n, k)
    _, s1, s2 = savgol_operators(n)
    eps2 = FeatureConfig().speed_eps ** 2
    for lo in sorted({0, 1, n - 1}):
        vel, acc, speed, a_lon, a_lat = banded_kinematics(xy, *savgol_bands(n, lo), eps2)
        for s, got in ((s1[lo:], vel), (s2[lo:], acc)):
            _close(got, np.einsum("ij,kjc->kic", s, xy), np.einsum("ij,kjc->kic", np.abs(s), np.abs(xy)))
        # after the products: the numpy formulas of features._kinematics, bit for bit
        sq = vel[..., 0] * vel[..., 0] + vel[..., 1] * vel[..., 1]
        root = np.sqrt(sq + eps2)
        want_lon, want_lat = along_across(vel, acc, root)
        assert np.array_equal(speed, sq / root)
        assert np.array_equal(a_lon, want_lon) and np.array_equal(a_lat, want_lat)


@pytest.mark.parametrize("n", [3, 9, 40, 181])
@pytest.mark.parametrize("origin", ["map", "centred"])
def test_numpy_batch_kinematics_equal_the_dense_torch_path(n, origin):
    """_kinematics on numpy (banded) against torch (the learners' dense product), lo = 0 and lo > 0."""
    xy = _roundabout(n, 25)
    if origin == "centred":
        xy = xy - xy.mean(axis=(0, 1))
    cfg = FeatureConfig()
    names = ("vel", "acc", "speed", "a_lon", "a_lat", "j_lon")
    whole = _kinematics(torch.as_tensor(xy), cfg)
    scale = {name: np.abs(getattr(whole, name).numpy()).max() for name in names}   # over all frames
    for lo in sorted({0, 1, n // 2, n - 2}):
        got = _kinematics(xy, cfg, lo)
        want = _kinematics(torch.as_tensor(xy), cfg, lo)
        assert got.lo == want.lo == lo
        for name in names:
            g, w = getattr(got, name), getattr(want, name).numpy()
            assert g.shape == w.shape, name
            assert np.abs(g - w).max() <= TOL[origin] * scale[name], name


@pytest.mark.parametrize("n", [4, 10, 60, 200])
@pytest.mark.parametrize("origin", ["map", "centred"])
def test_features_of_a_batch_equal_the_dense_path(n, origin):
    """feature_array on numpy (banded) against torch positions (dense products) and against the K == 1
    path of each trajectory alone (a dense product too), every feature, relative to its largest value."""
    xy = _roundabout(n, 30)
    ctx = _context(n)
    if origin == "centred":
        shift = xy.mean(axis=(0, 1))
        xy = xy - shift
        ctx = FeatureContext(ctx.v_des, other_xy=ctx.other_xy - shift, other_s=ctx.other_s, ego_s0=ctx.ego_s0)
    names = tuple(dict.fromkeys(NID_FEATURES + ID_FEATURES))
    got = feature_array(xy, ctx, names)
    want = feature_array(torch.as_tensor(xy), ctx, names)
    singles = np.stack([feature_array(x, ctx, names) for x in xy[:5]])
    scale = TOL[origin] * np.abs(want).max(axis=0)
    assert got.shape == (30, len(names)) and got.flags.c_contiguous
    assert np.all(np.abs(got - want) <= scale) and np.all(np.abs(got[:5] - singles) <= scale)
