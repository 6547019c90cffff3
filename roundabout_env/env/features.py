"""The non-interactive reward features of roundabout_env.features in numpy, for the env's per-step hot path.

roundabout_env.features is the reference implementation (float64 torch, batched, differentiable); a torch call
per 0.1 s step costs more than the rest of a step, and the env only needs the terms of the last
frame. These are the same formulas on the same Savitzky-Golay operators (tests check equality with
roundabout_env.features to 1e-9); the interaction features still go through roundabout_env.features.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from roundabout_env.kinematics import DT, savgol_operators

NUMPY_FEATURES = ("a_lon", "j_lon", "a_lat", "v_des")
SPEED_EPS = 1e-3   # m/s, roundabout_env.features.FeatureConfig.speed_eps


@lru_cache(maxsize=64)
def _last_rows(n: int) -> np.ndarray:
    """(4, n): the S1 and S2 rows of the last two frames of an n-frame window."""
    _, s1, s2 = savgol_operators(n)
    return np.ascontiguousarray(np.r_[s1[-2:], s2[-2:]])


def _kin(vel: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sq = (vel * vel).sum(-1)
    root = np.sqrt(sq + SPEED_EPS ** 2)
    return sq / root, (vel * acc).sum(-1) / root, (vel[..., 0] * acc[..., 1] - vel[..., 1] * acc[..., 0]) / root


def last_step_terms(xy: np.ndarray, v_des: float, names: tuple[str, ...]) -> np.ndarray:
    """(F,) per-step terms of the last frame of an (n, 2) window, as ``roundabout_env.features.per_step_terms(xy)[-1]``."""
    n = len(xy)
    va = _last_rows(n) @ xy                                  # (4, 2): vel[-2], vel[-1], acc[-2], acc[-1]
    speed, a_lon, a_lat = _kin(va[:2], va[2:])
    out = np.empty(len(names))
    for i, name in enumerate(names):
        if name == "a_lon":
            out[i] = a_lon[1] ** 2
        elif name == "a_lat":
            out[i] = a_lat[1] ** 2
        elif name == "v_des":
            out[i] = (speed[1] - v_des) ** 2
        elif name == "j_lon":
            out[i] = ((a_lon[1] - a_lon[0]) / DT) ** 2 * (n / (n - 1))
        else:
            raise ValueError(f"feature {name!r} has no numpy implementation (known: {', '.join(NUMPY_FEATURES)})")
    return out


def batch_features(xy: np.ndarray, v_des: float, names: tuple[str, ...]) -> np.ndarray:
    """(K, F) features (means of the per-step terms) of a (K, n, 2) batch, as ``roundabout_env.features.feature_array``."""
    k, n, _ = xy.shape
    _, s1, s2 = savgol_operators(n)
    vel = np.einsum("ij,kjd->kid", s1, xy)
    acc = np.einsum("ij,kjd->kid", s2, xy)
    speed, a_lon, a_lat = _kin(vel, acc)
    cols = []
    for name in names:
        if name == "a_lon":
            cols.append((a_lon ** 2).mean(1))
        elif name == "a_lat":
            cols.append((a_lat ** 2).mean(1))
        elif name == "v_des":
            cols.append(((speed - v_des) ** 2).mean(1))
        elif name == "j_lon":
            cols.append((np.diff(a_lon, axis=1) / DT) ** 2 @ np.ones(n - 1) / (n - 1))
        else:
            raise ValueError(f"feature {name!r} has no numpy implementation (known: {', '.join(NUMPY_FEATURES)})")
    return np.stack(cols, 1) if cols else np.zeros((k, 0))
