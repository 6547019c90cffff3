"""Kinematics from positions on the dataset's 0.1 s grid.

One implementation for recorded tracks, demonstrations, samples and the
environment: a Savitzky-Golay fit (window 11, order 3) written as linear
operators ``S_k`` of shape (N, N), so that ``S_1 @ xy`` is the velocity.
The same matrices serve numpy here and torch in :mod:`roundabout_env.features`, which
keeps the features differentiable with respect to positions.

Why smoothing: positions are stored to 1 mm, and third differences of raw
10 Hz positions amplify that rounding about 4500-fold (jerk RMS 1.4 m/s^3 of
pure noise); after the fit the jerk RMS of the same data is 0.6 m/s^3.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

DT = 0.1  # s, the INTERACTION recording rate
SG_WINDOW = 11
SG_ORDER = 3
SPEED_FLOOR = 1e-3  # m/s, below which heading and a_lon/a_lat directions are undefined


def along_across(vel, acc, norm):
    """(a_lon, a_lat) = ((v . a) / norm, (v x a) / norm): the acceleration along and across the velocity,
    with ``norm`` the caller's |v| guarded at standstill (numpy arrays or torch tensors, (..., 2) -> (...)).
    The one formula of the project: kinematics, the features and the feasibility check use it."""
    return (vel[..., 0] * acc[..., 0] + vel[..., 1] * acc[..., 1]) / norm, (vel[..., 0] * acc[..., 1] - vel[..., 1] * acc[..., 0]) / norm


def apply_operator(op: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``op @ x`` for numpy arrays (op (R, n), x (n, ...) -> (R, ...)), each output summed over op's columns in
    one fixed order (numpy's einsum, which calls no BLAS). OpenBLAS splits a product whose inner axis is this
    short (a horizon of n < ~50 frames) differently at another thread count, and ``@`` then gives other last
    bits: the features, and through them the tables, moved with the thread count."""
    return np.einsum("ij,j...->i...", op, x)


@lru_cache(maxsize=512)
def savgol_operators(n: int, window: int = SG_WINDOW, order: int = SG_ORDER,
                     dt: float = DT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S0, S1, S2): (n, n) matrices giving smoothed position, velocity, acceleration.

    Built by filtering the identity, so they equal ``scipy.signal.savgol_filter``
    with ``mode='interp'`` (polynomial fit of the first and last window at the ends).
    Short series shrink the window to the largest odd length that fits.
    """
    w, p = _window(n, window, order)
    if w < 3:  # two samples: finite differences
        s0 = np.eye(n)
        s1 = np.array([[-1.0, 1.0], [-1.0, 1.0]]) / dt
        return s0, s1, np.zeros((n, n))
    # imported here: scipy.signal is a second of start-up (it imports scipy.stats), and commands that never
    # smooth a series (--help, cache, train) should not pay it
    from scipy.signal import savgol_filter
    eye = np.eye(n)
    mats = tuple(np.ascontiguousarray(savgol_filter(eye, w, p, deriv=d, delta=dt, axis=0, mode="interp"))
                 for d in (0, 1, 2))
    for m in mats:
        m.setflags(write=False)
    return mats  # type: ignore[return-value]


def _window(n: int, window: int = SG_WINDOW, order: int = SG_ORDER) -> tuple[int, int]:
    if n < 2:
        raise ValueError(f"need at least 2 samples for kinematics, got {n}")
    w = min(window, n if n % 2 else n - 1)
    return w, min(order, w - 1)


def smooth(xy: np.ndarray, dt: float = DT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed positions, velocities and accelerations of an (N, ...) series.

    The same filter as :func:`savgol_operators`, applied in O(N): interior rows
    are one sliding dot product, the ends are the first/last rows of the
    operators of one window (long parked tracks run to thousands of frames,
    where (N, N) operators would be slow).
    """
    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    w, p = _window(n)
    if n <= 2 * w:
        return tuple(m @ xy.reshape(n, -1) for m in savgol_operators(n, dt=dt))  # type: ignore[return-value]
    h = w // 2
    edge = savgol_operators(w, dt=dt)
    windows = np.lib.stride_tricks.sliding_window_view(xy, w, axis=0)  # (n-w+1, ..., w)
    out = []
    for d in range(3):
        # the middle row of the one-window operator is the interior kernel
        y = np.empty_like(xy)
        y[h:n - h] = windows @ edge[d][h]
        y[:h] = edge[d][:h] @ xy[:w]
        y[n - h:] = edge[d][w - h:] @ xy[n - w:]
        out.append(y)
    return tuple(out)  # type: ignore[return-value]


@dataclass(frozen=True)
class Kinematics:
    """Smoothed kinematics of one trajectory, all arrays of length N (SI units)."""

    xy: np.ndarray        # (N, 2) smoothed positions
    vel: np.ndarray       # (N, 2)
    acc: np.ndarray       # (N, 2)
    speed: np.ndarray     # (N,)
    heading: np.ndarray   # (N,) rad, held where the vehicle stands still
    a_lon: np.ndarray     # (N,) (v . a) / |v|
    a_lat: np.ndarray     # (N,) (v x a) / |v|
    j_lon: np.ndarray     # (N-1,) backward difference of a_lon / dt


def kinematics(xy: np.ndarray, dt: float = DT) -> Kinematics:
    """Savitzky-Golay kinematics of an (N, 2) position series."""
    xy = np.asarray(xy, dtype=float)
    pos, vel, acc = smooth(xy, dt)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    a_lon, a_lat = along_across(vel, acc, np.maximum(speed, SPEED_FLOOR))
    heading = _held_heading(vel, speed)
    return Kinematics(pos, vel, acc, speed, heading, a_lon, a_lat, np.diff(a_lon) / dt)


def _held_heading(vel: np.ndarray, speed: np.ndarray, min_speed: float = 0.2) -> np.ndarray:
    """atan2(vy, vx) where moving; held at the last moving value at standstill."""
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    moving = speed > min_speed
    if not moving.any():
        return heading
    idx = np.where(moving, np.arange(len(speed)), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(moving))
    idx[:first] = first
    return heading[idx]
