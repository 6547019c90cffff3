"""Observations of SMIRLRoundabout-v0: the kinematics of the nearest agents (vectorised; highway-env's
KinematicObservation builds pandas frames and sorts by lane distance, a Python loop over every vehicle each
step), the ego's route frame beside them, and the highway-env types that work on a roundabout map.

Layout of ``Kinematics`` with ``route`` on (its default): one flat float32 vector, the (vehicles_count, F)
kinematics rows flattened row by row, then the ROUTE_FEATURES of the ego (see docs/observations-and-metrics.md).
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import (KinematicObservation, LidarObservation, ObservationType,
                                                 OccupancyGridObservation)

from roundabout_env.reference import ReferencePath, arc_length


def wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def route_frame(reference: ReferencePath, xy, heading, ahead) -> tuple[np.ndarray, ...]:
    """Where points (..., 2) with headings (...) are on a reference path, by its one Frenet projection:
    arc length s [m], lateral offset d [m, left +], heading error [rad, in [-pi, pi)] and the path's
    curvature [1/m, left turns +] at the distances ``ahead`` [m] beyond s (..., len(ahead)), held at the
    path's end."""
    s, d = reference.project(xy)
    _, h = reference.point(s)
    curv = np.interp(np.asarray(s)[..., None] + np.asarray(ahead, float), reference.s, reference.curvature)
    return s, d, wrap_angle(np.asarray(heading, float) - h), curv


def route_feature_names(ahead) -> tuple[str, ...]:
    """The route frame's entries: offset, heading error, one curvature per look-ahead distance, the distance
    left to the goal along the route, the speed limit."""
    return ("lateral_offset", "heading_error", *(f"curvature_{a:g}m" for a in ahead), "remaining_distance",
            "speed_limit")


def map_extent(road_map, centre) -> float:
    """The largest distance [m] along x or y of any lanelet bound point from the map's centre."""
    pts = np.concatenate([np.r_[np.asarray(l.left, float), np.asarray(l.right, float)]
                          for l in road_map.lanelets.values()])
    return float(np.abs(pts - np.asarray(centre, float)).max())


def longest_route(road_map) -> float:
    """The length [m] of the map's longest route (entry to exit), or of all its lanes together when the map
    lists no routes: the distance to the goal of any episode on the map is below it."""
    def length(lid):
        return float(arc_length(np.asarray(road_map.lanelets[lid].centerline, float))[-1])
    routes = getattr(road_map, "routes", None)
    if routes:
        return max(sum(length(l) for l in lanes) for lanes in routes.values())
    return sum(length(l) for l in road_map.lanelets)


class FastKinematics(KinematicObservation):
    """Rows: the ego, then its nearest agents within ``perception_distance`` sorted by Euclidean distance;
    with ``route``, the ego's route frame after the rows (the observation is then one flat vector).

    Same features, normalisation and padding as highway-env's ``Kinematics``; other agents' x, y, vx, vy are
    relative to the ego unless ``absolute``. The ego row's x, y are relative to the map centre (absolute
    map coordinates near 1000 m would clip to 1 after normalisation) and, with ``map_scaled_positions``,
    normalised by the map's extent plus ``map_margin`` instead of ``features_range`` (the outer arms of
    INTERACTION maps reach 64-113 m from the centre, beyond a perception-sized range).
    """

    def __init__(self, env, features, vehicles_count, features_range, absolute, normalize, clip,
                 perception_distance, see_behind, route=False, route_ahead=(), route_range=None,
                 map_scaled_positions=False, map_margin=0.0, **kwargs):
        super().__init__(env, features=list(features), vehicles_count=vehicles_count,
                         features_range={k: list(v) for k, v in features_range.items()}, absolute=absolute,
                         normalize=normalize, clip=clip, see_behind=see_behind)
        self.perception_distance = perception_distance
        self._ranges = [(i, *self.features_range[f]) for i, f in enumerate(self.features) if f in self.features_range]
        # (column, axis) of the x and y features
        self._xy_cols = [(self.features.index(f), c) for c, f in enumerate(("x", "y")) if f in self.features]
        self.route = bool(route)
        self.route_ahead = tuple(float(a) for a in route_ahead)
        self.route_names = route_feature_names(self.route_ahead) if self.route else ()
        self.route_range = dict(route_range or {})
        self.map_scaled_positions = map_scaled_positions
        self.map_margin = float(map_margin)

    def space(self):
        if getattr(self, "_space", None) is None:   # built once: highway-env makes a new Box every call
            shape = (self.vehicles_count, len(self.features))
            if self.route:
                shape = (self.vehicles_count * len(self.features) + len(self.route_names),)
            bound = 1.0 if self.normalize and self.clip else np.inf
            self._space = spaces.Box(-bound, bound, shape, np.float32)
        return self._space

    def split(self, observation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(kinematics rows (vehicles_count, F), route frame (len(route_names),)) of an observation."""
        obs = np.asarray(observation)
        k = self.vehicles_count * len(self.features)
        flat = obs.reshape(-1)
        return flat[:k].reshape(self.vehicles_count, len(self.features)), flat[k:]

    def _rows(self, xy, h, sp, length, width) -> np.ndarray:
        cols = []
        for f in self.features:
            if f == "presence":
                cols.append(np.ones(len(xy)))
            elif f == "x":
                cols.append(xy[:, 0])
            elif f == "y":
                cols.append(xy[:, 1])
            elif f == "vx":
                cols.append(sp * np.cos(h))
            elif f == "vy":
                cols.append(sp * np.sin(h))
            elif f == "heading":
                cols.append(h)
            elif f == "cos_h":
                cols.append(np.cos(h))
            elif f == "sin_h":
                cols.append(np.sin(h))
            elif f == "length":
                cols.append(length)
            elif f == "width":
                cols.append(width)
        return np.stack(cols, 1)

    def _map_scale(self) -> tuple[np.ndarray, float]:
        """The map's centre and the half side [m] of the square its x, y are normalised by."""
        net = self.env.network   # its centre, extent and longest route are set where it is built
        return net.centre, net.extent + self.map_margin

    def observe(self) -> np.ndarray:
        space = self.space()
        out = np.zeros((self.vehicles_count, len(self.features)))
        env = self.env
        ego = self.observer_vehicle
        if env.road is None or ego is None:
            return np.zeros(space.shape, space.dtype)
        rows = self._rows(np.asarray(ego.position, float)[None], np.array([ego.heading], float),
                          np.array([ego.speed], float), np.array([ego.LENGTH]), np.array([ego.WIDTH]))
        ego_row = rows[0].copy()
        centre, half = self._map_scale()
        # absolute rows are centred too when they are normalised by the map's extent
        centred = self.absolute and self.map_scaled_positions and self.normalize
        sc = env.scene   # the agents on the road as arrays (SMIRLRoundaboutEnv._update_scene)
        if len(sc["index"]) and self.vehicles_count > 1:
            rel = sc["xy"] - ego.position
            d = np.hypot(rel[:, 0], rel[:, 1])
            keep = d < self.perception_distance
            if not self.see_behind:
                keep &= rel @ ego.direction > -2 * ego.LENGTH
            idx = np.flatnonzero(keep)
            idx = idx[np.argsort(d[idx], kind="stable")][: self.vehicles_count - 1]
            near = self._rows(sc["xy"][idx], sc["heading"][idx], sc["speed"][idx], sc["length"][idx],
                              sc["width"][idx])
            if not self.absolute and len(idx):
                for f in ("x", "y", "vx", "vy"):
                    if f in self.features:
                        j = self.features.index(f)
                        near[:, j] -= ego_row[j]
            rows = np.concatenate((rows, near))   # not np.r_: it parses its index expression every step
        map_rows = slice(None) if self.absolute else slice(0, 1)   # rows whose x, y are map positions
        if not self.absolute or centred:
            for j, c in self._xy_cols:
                rows[map_rows, j] -= centre[c]
        raw_xy = rows[map_rows][:, [j for j, _ in self._xy_cols]].copy()
        if self.normalize:
            for j, lo, hi in self._ranges:
                rows[:, j] = -1.0 + 2.0 * (rows[:, j] - lo) / (hi - lo)
            if self.map_scaled_positions:
                for k, (j, _) in enumerate(self._xy_cols):
                    rows[map_rows, j] = raw_xy[:, k] / half
            if self.clip:
                rows = np.clip(rows, -1, 1)
        out[: len(rows)] = rows
        if self.order == "shuffled":
            env.np_random.shuffle(out[1:])
        if not self.route:
            return out.astype(space.dtype)
        return np.concatenate((out.ravel(), self._route())).astype(space.dtype)

    def _route(self) -> np.ndarray:
        """The ego's route frame (ROUTE_FEATURES), normalised by ``route_range`` when ``normalize``."""
        env, ego = self.env, self.observer_vehicle
        ref = env.demonstration.reference
        s, d, dh, curv = route_frame(ref, np.asarray(ego.position, float), ego.heading, self.route_ahead)
        values = np.concatenate(([d, dh], curv, [env.goal_s - s, env.demonstration.v_des]))
        if not self.normalize:
            return values
        if getattr(self, "_route_norm", (None,))[0] is not ref:   # the ranges of this episode's route
            rr = self.route_range
            lo_hi = np.array([rr["lateral_offset"], rr["heading_error"], *[rr["curvature"]] * len(curv),
                              [0.0, max(env.network.longest_route, ref.length)], rr["speed_limit"]], float)
            self._route_norm = (ref, lo_hi[:, 0], 2.0 / (lo_hi[:, 1] - lo_hi[:, 0]))
        _, lo, inv_half = self._route_norm
        values = -1.0 + (values - lo) * inv_half
        return np.clip(values, -1, 1) if self.clip else values


class ProposalObservation(ObservationType):
    """Dict observation of the proposal action: ``kinematics`` (the base observation) and ``proposals``,
    one row of features per offered trajectory (see ``ProposalAction`` / PROPOSAL_FEATURES)."""

    def __init__(self, env, base: ObservationType):
        super().__init__(env)
        self.base = base
        self._space = None

    def space(self) -> spaces.Dict:
        if self._space is None:
            from roundabout_env.env.actions import PROPOSAL_FEATURES
            k = self.env.action_type.k
            self._space = spaces.Dict({
                "kinematics": self.base.space(),
                "proposals": spaces.Box(-np.inf, np.inf, (k, len(PROPOSAL_FEATURES)), np.float32)})
        return self._space

    def observe(self) -> dict:
        return {"kinematics": self.base.observe(), "proposals": self.env.action_type.features.copy()}


class BoundedOccupancyGrid(OccupancyGridObservation):
    """highway-env's occupancy grid with the bounds its values have: [-1, 1] when clipped (highway-env
    declares an unbounded Box whatever ``clip`` says, which Gymnasium's checker warns about)."""

    def space(self) -> spaces.Box:
        if self.clip and not self.as_image:
            return spaces.Box(-1.0, 1.0, self.grid.shape, np.float32)
        return super().space()


# the highway-env types that work on a lanelet map (config.OBSERVATION_TYPES names them for the checks)
HIGHWAY_TYPES = {"OccupancyGrid": BoundedOccupancyGrid, "LidarObservation": LidarObservation}


def make_observation(env, cfg):
    """The observation type named by an ObservationConfig (its type is checked when the config is made)."""
    if cfg.type == "Kinematics":
        return FastKinematics(env, **{k: getattr(cfg, k) for k in (
            "features", "vehicles_count", "features_range", "absolute", "normalize", "clip",
            "perception_distance", "see_behind", "route_range", "map_scaled_positions", "map_margin")},
            route=cfg.route is not False, route_ahead=cfg.route_curvature_ahead)
    return HIGHWAY_TYPES[cfg.type](env, **cfg.options)
