"""Reference paths: polylines with arc length, heading, curvature, lateral room and Frenet projection."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from roundabout_env.kernels import project_polyline


def arc_length(xy: np.ndarray) -> np.ndarray:
    """Cumulative length along an (R, 2) polyline, starting at 0."""
    return np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]


def resample_polyline(xy: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` metres along a polyline (the last point kept)."""
    s = arc_length(xy)
    grid = np.r_[np.arange(0.0, s[-1], step), s[-1]]
    return np.c_[np.interp(grid, s, xy[:, 0]), np.interp(grid, s, xy[:, 1])]


@dataclass(frozen=True, eq=False)
class ReferencePath:
    """A route's centreline, resampled about every metre.

    ``left_width`` / ``right_width`` are the distances from the centreline to the
    left and right road bounds at each station (the room a vehicle's centre has,
    before its own half width).
    """

    xy: np.ndarray            # (R, 2)
    left_width: np.ndarray    # (R,)
    right_width: np.ndarray   # (R,)
    lanelet_ids: tuple[int, ...] = ()
    s: np.ndarray = field(init=False)
    heading: np.ndarray = field(init=False)
    curvature: np.ndarray = field(init=False)

    def __post_init__(self):
        xy = np.asarray(self.xy, float)
        s = arc_length(xy)
        d = np.gradient(xy, s, axis=0)
        dd = np.gradient(d, s, axis=0)
        heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        curv = (d[:, 0] * dd[:, 1] - d[:, 1] * dd[:, 0]) / np.maximum(np.hypot(d[:, 0], d[:, 1]) ** 3, 1e-9)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "heading", heading)
        object.__setattr__(self, "curvature", curv)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def point(self, s) -> tuple[np.ndarray, np.ndarray]:
        """Positions (..., 2) and headings (...) at arc lengths ``s`` (clamped to the path)."""
        s = np.clip(np.asarray(s, float), 0.0, self.length)
        xy = np.stack([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])], -1)
        return xy, np.interp(s, self.s, self.heading)

    def frenet_point(self, s, d) -> np.ndarray:
        """Cartesian positions of Frenet coordinates (s along, d to the left)."""
        xy, h = self.point(s)
        d = np.asarray(d, float)
        return xy + np.stack([-np.sin(h), np.cos(h)], -1) * d[..., None]

    def width_at(self, s) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) room at arc lengths ``s``."""
        return np.interp(s, self.s, self.left_width), np.interp(s, self.s, self.right_width)

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frenet coordinates (s, d) of points (..., 2): arc length of the closest point, signed offset (left +)."""
        pts = np.asarray(xy, float)
        shape = pts.shape[:-1]
        pts = pts.reshape(-1, 2)
        a, b = self.xy[:-1], self.xy[1:]
        ab = b - a
        L2 = np.maximum((ab ** 2).sum(1), 1e-12)
        # every point against every segment, compiled (the numpy form built (P, R) temporaries)
        s_out, d_out = project_polyline(np.ascontiguousarray(pts), np.ascontiguousarray(a), ab, L2, self.s)
        return s_out.reshape(shape), d_out.reshape(shape)
