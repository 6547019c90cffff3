"""Step II: smooth the piecewise-linear DEB paths by pure-pursuit tracking with a kinematic bicycle.

All paths are tracked at once, integrating over arc length with a fixed step, from the ego's
initial position and heading; the result is sampled on a uniform arc-length grid (the step), so
that positions at any s(t) are one linear interpolation away (see :meth:`SmoothPaths.at`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roundabout_env.kernels import lerp_rows
from roundabout_env.reference import ReferencePath

from irl.sampler.config import SmoothingConfig
from irl.sampler.kernels import pose_rows, pursuit_advance, pursuit_targets
from irl.sampler.paths import PathSet


@dataclass(frozen=True, eq=False)
class SmoothPaths:
    """Smoothed paths on a common arc-length grid ``ds * arange(M)`` (own arc length, from the start)."""

    ds: float
    xy: np.ndarray          # (P, M, 2)
    heading: np.ndarray     # (P, M)
    curvature: np.ndarray   # (P, M)
    s_ref: np.ndarray       # (P, M) arc length of the projection on the reference path

    @property
    def length(self) -> float:
        return self.ds * (self.xy.shape[1] - 1)

    def at(self, p: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions (..., 2), headings and curvatures of paths ``p`` (...) at own arc lengths ``s`` (...), each in
        an array of its own (a view of one shared buffer would keep all of it alive, e.g. in a loaded sample set)."""
        return (*self.pose_at(p, s), self.curvature_at(p, s))

    def pose_at(self, p: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The positions and headings of :meth:`at` alone (written in their final layout)."""
        s = np.asarray(s, float)
        shape = np.broadcast_shapes(np.shape(p), s.shape)
        rows = np.broadcast_to(np.asarray(p, np.int64), shape).ravel()
        xy, h = pose_rows(np.ascontiguousarray(self.xy, float), np.ascontiguousarray(self.heading, float), rows,
                          np.ascontiguousarray(np.broadcast_to(s, shape).ravel()), float(self.ds))
        return xy.reshape(*shape, 2), h.reshape(shape)

    def curvature_at(self, p: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The curvatures of :meth:`at` alone (the same interpolation, without positions and headings)."""
        return self._lerp((self.curvature,), p, s)[0]

    def _lerp(self, tables, p: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Tables (P, M) interpolated on rows ``p`` at own arc lengths ``s``: (C, ...)."""
        s = np.asarray(s, float)
        shape = np.broadcast_shapes(np.shape(p), s.shape)
        rows = np.broadcast_to(np.asarray(p, np.int64), shape).ravel()
        return lerp_rows(np.stack(tables), rows, np.broadcast_to(s, shape).ravel(), float(self.ds)).reshape(len(tables), *shape)

    def subset(self, idx: np.ndarray) -> "SmoothPaths":
        return SmoothPaths(self.ds, self.xy[idx], self.heading[idx], self.curvature[idx], self.s_ref[idx])

    def own_s(self, s_ref: float) -> np.ndarray:
        """(P,) own arc length at which each path reaches reference arc length ``s_ref``."""
        grid = self.ds * np.arange(self.xy.shape[1])
        return np.array([np.interp(s_ref, np.maximum.accumulate(r), grid) for r in self.s_ref])


def smooth_paths(ref: ReferencePath, paths: PathSet, xy0: np.ndarray, heading0: float, v_des: float,
                 length: float, cfg: SmoothingConfig) -> SmoothPaths:
    """Track every path of ``paths`` for ``length`` metres starting at pose (xy0, heading0)."""
    P = len(paths.d)
    M = int(np.ceil(length / cfg.step)) + 1
    kmax = np.tan(cfg.max_steer) / cfg.wheelbase
    # look-ahead grows with a nominal speed: the speed limit, lowered in curves
    v_nom = np.minimum(v_des, np.sqrt(cfg.nominal_a_lat / np.maximum(np.abs(ref.curvature), 1e-6)))
    look = cfg.lookahead_min + cfg.lookahead_gain * v_nom
    x = np.full(P, float(xy0[0]))
    y = np.full(P, float(xy0[1]))
    yaw = np.full(P, float(heading0))
    s_est = np.full(P, float(paths.s[0]))
    xy = np.empty((P, M, 2))
    hd = np.empty((P, M))
    kap = np.empty((P, M))
    sr = np.empty((P, M))
    tables = [np.ascontiguousarray(a, float) for a in (ref.s, ref.xy[:, 0], ref.xy[:, 1], ref.heading, look)]
    d = np.ascontiguousarray(paths.d, float)
    dx, dy = np.empty(P), np.empty(P)
    for m in range(M):   # the step's loops are compiled; the angle to the target is numpy's arctan2
        pursuit_targets(*tables, d, float(paths.s[0]), float(paths.s[1] - paths.s[0]), x, y, s_est, dx, dy)
        pursuit_advance(np.arctan2(dy, dx), dx, dy, x, y, yaw, s_est, kmax, float(cfg.step), m, xy, hd, kap, sr)
    # the steering command is piecewise constant per step; average neighbours for a continuous curvature
    kap[:, 1:-1] = 0.25 * kap[:, :-2] + 0.5 * kap[:, 1:-1] + 0.25 * kap[:, 2:]
    return SmoothPaths(cfg.step, xy, hd, kap, sr)
