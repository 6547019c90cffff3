"""Kinematics of the nearest agents, vectorised (highway-env's KinematicObservation builds pandas frames
and sorts by lane distance, a Python loop over every vehicle each step)."""
from __future__ import annotations

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import KinematicObservation, ObservationType, observation_factory


class FastKinematics(KinematicObservation):
    """Rows: the ego, then its nearest agents within ``perception_distance`` sorted by Euclidean distance.

    Same features, normalisation and padding as highway-env's ``Kinematics``; other agents' x, y, vx, vy are
    relative to the ego unless ``absolute``. The ego row's x, y are relative to the map centre (absolute
    map coordinates near 1000 m would clip to 1 after normalisation).
    """

    def __init__(self, env, features, vehicles_count, features_range, absolute, normalize, clip,
                 perception_distance, see_behind, **kwargs):
        super().__init__(env, features=list(features), vehicles_count=vehicles_count,
                         features_range={k: list(v) for k, v in features_range.items()}, absolute=absolute,
                         normalize=normalize, clip=clip, see_behind=see_behind)
        self.perception_distance = perception_distance
        self._ranges = [(i, *self.features_range[f]) for i, f in enumerate(self.features) if f in self.features_range]

    def space(self):
        if getattr(self, "_space", None) is None:   # built once: highway-env makes a new Box every call
            shape = (self.vehicles_count, len(self.features))
            bound = 1.0 if self.normalize and self.clip else np.inf
            self._space = spaces.Box(-bound, bound, shape, np.float32)
        return self._space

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

    def observe(self) -> np.ndarray:
        space = self.space()
        out = np.zeros((self.vehicles_count, len(self.features)))
        env = self.env
        ego = self.observer_vehicle
        if env.road is None or ego is None:
            return out.astype(space.dtype)
        rows = self._rows(np.asarray(ego.position, float)[None], np.array([ego.heading], float),
                          np.array([ego.speed], float), np.array([ego.LENGTH]), np.array([ego.WIDTH]))
        ego_row = rows[0].copy()
        if not self.absolute:
            centre = getattr(env.road.network, "centre", np.zeros(2))
            for f, c in (("x", 0), ("y", 1)):
                if f in self.features:
                    rows[0, self.features.index(f)] -= centre[c]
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
        if self.normalize:
            for j, lo, hi in self._ranges:
                rows[:, j] = -1.0 + 2.0 * (rows[:, j] - lo) / (hi - lo)
            if self.clip:
                rows = np.clip(rows, -1, 1)
        out[: len(rows)] = rows
        if self.order == "shuffled":
            env.np_random.shuffle(out[1:])
        return out.astype(space.dtype)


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


def make_observation(env, cfg):
    """The observation type named by an ObservationConfig."""
    if cfg.type == "Kinematics":
        return FastKinematics(env, **{k: getattr(cfg, k) for k in (
            "features", "vehicles_count", "features_range", "absolute", "normalize", "clip",
            "perception_distance", "see_behind")})
    options = {"type": cfg.type, **cfg.options}
    try:
        return observation_factory(env, options)
    except ValueError as e:
        from roundabout_env.env.config import ConfigError
        raise ConfigError(f"config.observation.type: {cfg.type!r} is not a highway-env observation type ({e})") from None
