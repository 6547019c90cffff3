"""Drivable routes of the synthetic roundabout and the tables that relate positions on two routes."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.ndimage import gaussian_filter1d

from roundabout_env.lanelets import blend_centrelines
from roundabout_env.synthetic.config import ARMS
from roundabout_env.synthetic.geometry import LanePlan, RoundaboutGeometry, lanelet_name

DS = 0.25   # metres between route grid points


@dataclass(frozen=True, eq=False)
class Route:
    """A smoothed route centreline on a uniform arc-length grid, with its lanelets' intervals."""

    entry: str
    exit: str
    lanelets: tuple[str, ...]
    xy: np.ndarray             # (n, 2) points every DS metres
    curvature: np.ndarray      # (n,)
    heading: np.ndarray        # (n,)
    starts: np.ndarray         # (len(lanelets),) arc length where each lanelet starts
    ends: np.ndarray           # a lane change's two lanelets share one interval, the one the change spans
    plan: LanePlan = LanePlan()
    ring_lane: int = 0         # the ring lane its entry joins

    @property
    def length(self) -> float:
        return (len(self.xy) - 1) * DS

    @property
    def merge_s(self) -> float:
        """Arc length of the point where this route's entry joins the ring."""
        return float(self.starts[self.lanelets.index(lanelet_name(self.entry, "ring_merge", self.ring_lane))])

    @property
    def yield_s(self) -> float:
        """Arc length of the yield line (start of the entry's last lanelet)."""
        return float(self.starts[self.lanelets.index(lanelet_name(self.entry, "entry_3", self.plan.enter))])

    @property
    def lane_changes(self) -> list[tuple[float, str, str]]:
        """(arc length where it crosses the divider, from lanelet, to lanelet) of every lane change."""
        return [(float(self.starts[k] + self.ends[k]) / 2, a, b)
                for k, (a, b) in enumerate(zip(self.lanelets, self.lanelets[1:])) if self.starts[k + 1] == self.starts[k]]

    def position(self, s: np.ndarray) -> np.ndarray:
        g = np.arange(len(self.xy)) * DS
        return np.c_[np.interp(s, g, self.xy[:, 0]), np.interp(s, g, self.xy[:, 1])]


def _smooth_route(geometry: RoundaboutGeometry, entry: str, exit: str, sigma: float,
                  plan: LanePlan | None = None) -> Route:
    names = geometry.route(entry, exit, plan)
    ll = geometry.lanelets
    # a lanelet followed by its side neighbour is one lane change: one piece blending their centrelines
    change = [k > 0 and (ll[n].arm, ll[n].part) == (ll[names[k - 1]].arm, ll[names[k - 1]].part)
              for k, n in enumerate(names)]
    pieces, owner = [], []
    for k, n in enumerate(names):
        if change[k]:
            pieces[-1] = blend_centrelines(ll[names[k - 1]].centre, ll[n].centre)
        else:
            pieces.append(ll[n].centre)
        owner.append(len(pieces) - 1)
    raw = np.vstack([pieces[0]] + [p[1:] for p in pieces[1:]])
    seg = np.hypot(*np.diff(raw, axis=0).T)
    s_raw = np.r_[0.0, np.cumsum(seg)]
    bounds_raw = np.cumsum([0.0] + [float(np.hypot(*np.diff(p, axis=0).T).sum()) for p in pieces])
    # dense resampling of the polyline, extended straight beyond both ends so that smoothing keeps them
    grid = np.arange(0.0, s_raw[-1] + DS / 2, DS)
    grid[-1] = s_raw[-1]
    dense = np.c_[np.interp(grid, s_raw, raw[:, 0]), np.interp(grid, s_raw, raw[:, 1])]
    pad = int(np.ceil(4 * sigma / DS)) + 1
    t0 = (dense[1] - dense[0]) / np.linalg.norm(dense[1] - dense[0])
    t1 = (dense[-1] - dense[-2]) / np.linalg.norm(dense[-1] - dense[-2])
    ext = np.vstack([dense[0] - t0 * DS * np.arange(pad, 0, -1)[:, None], dense,
                     dense[-1] + t1 * DS * np.arange(1, pad + 1)[:, None]])
    sm = gaussian_filter1d(ext, sigma / DS, axis=0, mode="nearest")[pad:-pad] if sigma > 0 else dense
    s_sm = np.r_[0.0, np.cumsum(np.hypot(*np.diff(sm, axis=0).T))]
    # uniform grid in the smoothed arc length; lanelet bounds carried over through the raw arc length
    n = int(np.floor(s_sm[-1] / DS)) + 1
    g = np.arange(n) * DS
    xy = np.c_[np.interp(g, s_sm, sm[:, 0]), np.interp(g, s_sm, sm[:, 1])]
    b = np.interp(bounds_raw, grid, s_sm)
    d = np.gradient(xy, DS, axis=0)
    dd = np.gradient(d, DS, axis=0)
    curv = (d[:, 0] * dd[:, 1] - d[:, 1] * dd[:, 0]) / np.maximum(np.hypot(d[:, 0], d[:, 1]) ** 3, 1e-9)
    heading = np.arctan2(d[:, 1], d[:, 0])
    plan = plan or geometry.plans(entry, exit)[0]
    return Route(entry, exit, tuple(names), xy, curv, heading, b[:-1][owner], b[1:][owner], plan,
                 geometry.ring_lane_of(plan.enter))


@dataclass(frozen=True, eq=False)
class RouteSet:
    """The routes (every entry to every other exit, in each of its lane plans) and lookup tables between
    pairs of them.

    ``offset[i, j, k]``: add it to the arc length of a vehicle on route j at grid index k to get its
    position along route i (NaN: not comparable). Shared lanelets give an exact correspondence;
    before a common merge point positions are compared by distance left to the merge ("virtual
    vehicles", flagged in ``is_merge``); just after a diverge by distance since the diverge.
    """

    geometry: RoundaboutGeometry
    sigma: float
    lookahead: float

    @cached_property
    def routes(self) -> list[Route]:
        return [_smooth_route(self.geometry, a, b, self.sigma, plan) for a in ARMS for b in ARMS if a != b
                for plan in self.geometry.plans(a, b)]

    def index(self, entry: str, exit: str, plan: LanePlan | None = None) -> int:
        return next(k for k, r in enumerate(self.routes)
                    if r.entry == entry and r.exit == exit and (plan is None or r.plan == plan))

    @cached_property
    def n_grid(self) -> int:
        return max(len(r.xy) for r in self.routes)

    @cached_property
    def tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(offset (R, R, n), is_merge (R, R, n), merge_other (R, R)).

        ``merge_other[i, j]``: arc length on route j of route i's merge point when route j reaches
        it from the ring (a conflicting route), else NaN.
        """
        R, n = len(self.routes), self.n_grid
        ll, lanes = self.geometry.lanelets, self.geometry.config.ring_lanes
        off = np.full((R, R, n), np.nan)
        is_merge = np.zeros((R, R, n), bool)
        merge_other = np.full((R, R), np.nan)
        g = np.arange(n) * DS
        for i, ri in enumerate(self.routes):
            pos_i = {name: k for k, name in enumerate(ri.lanelets)}
            # the merge lanelets of the ring lanes route i's entry joins or crosses
            merges_i = [lanelet_name(ri.entry, "ring_merge", k) for k in range(ri.ring_lane, lanes)]
            for j, rj in enumerate(self.routes):
                for k, name in enumerate(rj.lanelets):
                    lo, hi = rj.starts[k], rj.ends[k]
                    sel = (g >= lo) & (g <= hi)
                    if name in pos_i:
                        off[i, j, sel] = ri.starts[pos_i[name]] - lo
                        continue
                    # (a lanelet entered by a lane change shares its interval with the one before it)
                    prev = rj.lanelets[k - 1] if k > 0 and rj.starts[k - 1] < lo else None
                    if prev in pos_i and pos_i[prev] + 1 < len(ri.lanelets):
                        # just after a diverge: distance since the diverge point, over the shorter branch
                        other = ri.lanelets[pos_i[prev] + 1]
                        span = min(hi - lo, ri.ends[pos_i[other]] - ri.starts[pos_i[other]])
                        sel &= g <= lo + span
                        off[i, j, sel] = ri.ends[pos_i[prev]] - lo
                # route i's merge, reached by route j from the ring (on any lane route i joins or crosses)
                for m in merges_i:
                    if m in rj.lanelets and ll[rj.lanelets[rj.lanelets.index(m) - 1]].part != "entry_3":
                        sm_j = rj.starts[rj.lanelets.index(m)]
                        merge_other[i, j] = np.fmin(merge_other[i, j], sm_j)
                # any merge both routes pass, from different predecessors: compare distances to it
                for k, name in enumerate(rj.lanelets):
                    if ll[name].part == "ring_merge" and name in pos_i and k > 0 and pos_i[name] > 0 \
                            and rj.lanelets[k - 1] != ri.lanelets[pos_i[name] - 1]:
                        s_j, s_i = rj.starts[k], ri.starts[pos_i[name]]
                        sel = (g >= s_j - self.lookahead) & (g < s_j) & np.isnan(off[i, j])
                        off[i, j, sel] = s_i - s_j
                        is_merge[i, j, sel] = True
        return off, is_merge, merge_other
