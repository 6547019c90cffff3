"""Kinematics of the nearest agents, vectorised (highway-env's KinematicObservation builds pandas frames
and sorts by lane distance, a Python loop over every vehicle each step)."""
from __future__ import annotations

import numpy as np
from highway_env.envs.common.observation import KinematicObservation, observation_factory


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

    def _rows(self, vehicles) -> np.ndarray:
        cols = []
        pos = np.array([v.position for v in vehicles], float).reshape(-1, 2)
        h = np.array([v.heading for v in vehicles], float)
        sp = np.array([v.speed for v in vehicles], float)
        for f in self.features:
            if f == "presence":
                cols.append(np.ones(len(vehicles)))
            elif f == "x":
                cols.append(pos[:, 0])
            elif f == "y":
                cols.append(pos[:, 1])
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
                cols.append(np.array([v.LENGTH for v in vehicles], float))
            elif f == "width":
                cols.append(np.array([v.WIDTH for v in vehicles], float))
        return np.stack(cols, 1) if vehicles else np.zeros((0, len(self.features)))

    def observe(self) -> np.ndarray:
        out = np.zeros((self.vehicles_count, len(self.features)))
        road = self.env.road
        ego = self.observer_vehicle
        if road is None or ego is None:
            return out.astype(self.space().dtype)
        others = [v for v in road.vehicles if v is not ego]
        rows = self._rows([ego])
        if not self.absolute:
            centre = getattr(road.network, "centre", np.zeros(2))
            for f, c in (("x", 0), ("y", 1)):
                if f in self.features:
                    rows[0, self.features.index(f)] -= centre[c]
        if others and self.vehicles_count > 1:
            pos = np.array([v.position for v in others])
            d = np.hypot(*(pos - ego.position).T)
            keep = d < self.perception_distance
            if not self.see_behind:
                keep &= (pos - ego.position) @ ego.direction > -2 * ego.LENGTH
            idx = np.flatnonzero(keep)
            idx = idx[np.argsort(d[idx], kind="stable")][: self.vehicles_count - 1]
            near = self._rows([others[i] for i in idx])
            if not self.absolute and len(idx):
                ego_row = self._rows([ego])[0]
                for f in ("x", "y", "vx", "vy"):
                    if f in self.features:
                        j = self.features.index(f)
                        near[:, j] -= ego_row[j]
            rows = np.r_[rows, near]
        if self.normalize:
            for j, lo, hi in self._ranges:
                rows[:, j] = -1.0 + 2.0 * (rows[:, j] - lo) / (hi - lo)
            if self.clip:
                rows = np.clip(rows, -1, 1)
        out[: len(rows)] = rows
        if self.order == "shuffled":
            self.env.np_random.shuffle(out[1:])
        return out.astype(self.space().dtype)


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
        from .config import ConfigError
        raise ConfigError(f"config.observation.type: {cfg.type!r} is not a highway-env observation type ({e})") from None
