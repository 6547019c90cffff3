"""Closed-loop driving metrics of an SMIRLRoundabout-v0 episode, named after nuPlan's where one exists.

:class:`DrivingMonitor` is updated once per simulated frame (0.1 s) with the ego and the scene's agents as
arrays, and summarises the episode into a flat dict (``info["metrics"]``). The definitions, units and
limits are in docs/observations-and-metrics.md. Collisions and their attribution are counted by the env
(``_collisions``); this module measures how close the ego came and how it drove.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from roundabout_env.geometry import rectangles_overlap
from roundabout_env.kinematics import DT, kinematics


@dataclass(frozen=True)
class ComfortLimits:
    """nuPlan's ``ego_is_comfortable`` bounds (nuplan-devkit's metric configuration, also used by NAVSIM's
    PDM score): the ego is comfortable while its smoothed kinematics stay inside all of them."""

    min_lon_accel: float = -4.05    # m/s^2
    max_lon_accel: float = 2.40     # m/s^2
    max_abs_lat_accel: float = 4.89  # m/s^2
    max_abs_lon_jerk: float = 4.13  # m/s^3
    max_abs_mag_jerk: float = 8.37  # m/s^3


COMFORT = ComfortLimits()
TTC_HORIZON = 3.0            # s: constant-velocity look-ahead of the time to collision (nuPlan's)
WRONG_WAY_WINDOW = 10        # frames (1 s) over which driving against the lanes is summed (nuPlan's)
WRONG_WAY_LIMITS = (2.0, 6.0)  # m against the lanes within the window: score 0.5 beyond the first, 0 beyond the second
LANE_TOLERANCE = 1.5         # m: centrelines this much farther than the closest one may be the ego's lane too
OVERSPEED_SCALE = 2.23       # m/s: mean excess over the limit that scores speed_limit_compliance 0 (nuPlan's)


_LON = np.array([0.5, 0.5, -0.5, -0.5])   # corners front-left, front-right, rear-right, rear-left
_LAT = np.array([0.5, -0.5, -0.5, 0.5])


def footprint(xy, heading, length, width) -> np.ndarray:
    """Corners (..., 4, 2) of oriented rectangles with centres (..., 2), headings, lengths and widths (...)."""
    xy, h = np.asarray(xy, float), np.asarray(heading, float)
    c, s = np.cos(h)[..., None], np.sin(h)[..., None]
    lon = _LON * np.asarray(length, float)[..., None]
    lat = _LAT * np.asarray(width, float)[..., None]
    return xy[..., None, :] + np.stack([lon * c - lat * s, lon * s + lat * c], -1)


def time_to_collision(xy, heading, speed, length, width, others: dict, horizon: float = TTC_HORIZON,
                      dt: float = DT) -> float:
    """The first time [s] within ``horizon`` at which the ego and any vehicle of ``others`` (arrays ``xy``,
    ``heading``, ``speed``, ``length``, ``width``), all moving on at constant velocity, overlap (0 when they
    overlap now); inf when none does."""
    if len(others["xy"]) == 0:
        return np.inf
    t = np.arange(0.0, horizon + dt / 2, dt)
    v_ego = speed * np.array([np.cos(heading), np.sin(heading)])
    v_oth = others["speed"][:, None] * np.stack([np.cos(others["heading"]), np.sin(others["heading"])], -1)
    rel0 = others["xy"] - xy
    reach = np.hypot(length, width) / 2 + np.hypot(others["length"], others["width"]) / 2
    closing = np.hypot(*(v_oth - v_ego).T) * horizon
    near = np.flatnonzero(np.hypot(*rel0.T) <= reach + closing)   # others cannot meet the ego in time
    if len(near) == 0:
        return np.inf
    ego_at = xy + t[:, None] * v_ego                                          # (T, 2)
    oth_at = others["xy"][near][None] + t[:, None, None] * v_oth[near][None]  # (T, A, 2)
    # only the (time, vehicle) pairs whose circumcircles touch go to the exact rectangle test
    ti, ai = np.nonzero(np.hypot(*(oth_at - ego_at[:, None]).transpose(2, 0, 1)) <= reach[near])
    if len(ti) == 0:
        return np.inf
    k = near[ai]
    hit = rectangles_overlap(ego_at[ti], heading, length, width, oth_at[ti, ai], others["heading"][k],
                             others["length"][k], others["width"][k])
    return float(t[ti[hit]].min()) if hit.any() else np.inf


class DrivingMonitor:
    """Per-frame measurements of the ego (off-road corners, driving direction, gaps, time to collision,
    speed over the limit), summarised by :meth:`summary`."""

    def __init__(self, network, speed_limit: float, offroad_margin: float):
        self.network = network
        self.speed_limit = float(speed_limit)
        self.margin = float(offroad_margin)
        self.ever_offroad = False
        self.offroad_frames = 0
        self.against = [0.0]      # m driven against the closest lane's direction, per frame
        self.min_gap = np.inf
        self.min_ttc = np.inf
        self.excess = [0.0]       # m/s over the speed limit, per frame
        self._last_xy = None

    def offroad(self, ego) -> bool:
        """Whether any corner of the ego's footprint lies farther than the margin outside the drivable area."""
        corners = footprint(ego.position, ego.heading, ego.LENGTH, ego.WIDTH)
        return not bool(np.all(self.network.on_road(corners, self.margin)))

    def update(self, ego, scene: dict) -> bool:
        """Measure the frame just simulated; returns whether the ego's footprint is off the road now."""
        xy = np.asarray(ego.position, float)
        off = self.offroad(ego)
        self.ever_offroad |= off
        self.offroad_frames += off
        if self._last_xy is not None:
            step = xy - self._last_xy
            # against the lane that suits the ego best among those it may be on
            lanes = self.network.lane_headings_near(xy, LANE_TOLERANCE)
            along = step[0] * np.cos(lanes) + step[1] * np.sin(lanes)
            self.against.append(max(0.0, -float(along.max())))
        self._last_xy = xy.copy()
        self.excess.append(max(0.0, float(ego.speed) - self.speed_limit))
        if len(scene["xy"]):
            # only vehicles that may be closer than the least gap so far are measured exactly
            lower = np.hypot(*(scene["xy"] - xy).T) - np.hypot(scene["length"], scene["width"]) / 2 \
                - np.hypot(ego.LENGTH, ego.WIDTH) / 2
            k = np.flatnonzero(lower < self.min_gap)
            if len(k):
                ego_poly = shapely.Polygon(footprint(xy, ego.heading, ego.LENGTH, ego.WIDTH))
                polys = shapely.polygons(footprint(scene["xy"][k], scene["heading"][k], scene["length"][k],
                                                   scene["width"][k]))
                self.min_gap = min(self.min_gap, float(shapely.distance(ego_poly, polys).min()))
            self.min_ttc = min(self.min_ttc, time_to_collision(xy, ego.heading, ego.speed, ego.LENGTH, ego.WIDTH,
                                                               scene))
        return off

    def start(self, ego, scene: dict) -> bool:
        """Measure the episode's first frame (the initial state); returns whether the ego is off the road."""
        self._last_xy = None
        return self.update(ego, scene)

    def summary(self, driven_xy: np.ndarray) -> dict:
        against = np.asarray(self.against)
        window = np.convolve(against, np.ones(WRONG_WAY_WINDOW))[: len(against)] if len(against) else against
        wrong = float(window.max()) if len(window) else 0.0
        excess = np.asarray(self.excess)
        out = {"drivable_area_compliance": not self.ever_offroad, "offroad_frames": int(self.offroad_frames),
               "max_wrong_way_progress_m": wrong, "wrong_way": wrong > WRONG_WAY_LIMITS[0],
               "driving_direction_compliance": 1.0 if wrong <= WRONG_WAY_LIMITS[0] else
               0.5 if wrong <= WRONG_WAY_LIMITS[1] else 0.0,
               "min_gap_m": float(self.min_gap), "min_time_to_collision_s": float(self.min_ttc),
               "max_speed_limit_excess": float(excess.max()),
               "speed_limit_compliance": max(0.0, 1.0 - float(excess.mean()) / OVERSPEED_SCALE)}
        out.update(comfort(driven_xy))
        return out


def comfort(driven_xy: np.ndarray, limits: ComfortLimits = COMFORT) -> dict:
    """Peak smoothed accelerations and jerks of a driven trajectory (the project's Savitzky-Golay kinematics,
    :func:`roundabout_env.kinematics.kinematics`) and whether they stay inside ``limits``."""
    xy = np.asarray(driven_xy, float)
    if len(xy) < 3:
        return {"max_lon_accel": 0.0, "min_lon_accel": 0.0, "max_abs_lat_accel": 0.0, "max_abs_lon_jerk": 0.0,
                "max_abs_mag_jerk": 0.0, "ego_is_comfortable": True}
    kin = kinematics(xy)
    jerk = np.hypot(*(np.diff(kin.acc, axis=0) / DT).T)
    out = {"max_lon_accel": float(kin.a_lon.max()), "min_lon_accel": float(kin.a_lon.min()),
           "max_abs_lat_accel": float(np.abs(kin.a_lat).max()), "max_abs_lon_jerk": float(np.abs(kin.j_lon).max()),
           "max_abs_mag_jerk": float(jerk.max())}
    out["ego_is_comfortable"] = bool(
        out["min_lon_accel"] >= limits.min_lon_accel and out["max_lon_accel"] <= limits.max_lon_accel
        and out["max_abs_lat_accel"] <= limits.max_abs_lat_accel
        and out["max_abs_lon_jerk"] <= limits.max_abs_lon_jerk and out["max_abs_mag_jerk"] <= limits.max_abs_mag_jerk)
    return out
