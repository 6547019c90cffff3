"""SampleSet: the proposals for one demonstration, and how a set is stored in the cache and read back.

:func:`irl.sampler.steps.sample` builds one.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np

from irl.sampler.smoothing import SmoothPaths

FORMAT_VERSION = 3   # 3: stored uncompressed, with the features computed of the set


@dataclass(frozen=True, eq=False)
class SampleSet:
    """K feasible trajectories on a demonstration's N-frame grid, all starting at its initial state."""

    key: str
    xy: np.ndarray                  # (K, N, 2) float64 positions
    speed: np.ndarray               # (K, N) m/s
    accel: np.ndarray               # (K, N) m/s^2 longitudinal
    heading: np.ndarray             # (K, N) rad
    decision: np.ndarray            # (K,) "free" / "yield" / "pass"
    path_index: np.ndarray          # (K,) index into paths_xy
    suggestion_index: np.ndarray    # (K,) index into the suggested_* arrays
    suggested_speed: np.ndarray     # (S, N) suggested (time-optimal) profiles, for plots
    suggested_xy: np.ndarray        # (S, N, 2)
    suggested_path: np.ndarray      # (S,)
    suggested_decision: np.ndarray  # (S,)
    paths_xy: np.ndarray            # (P, M, 2) smoothed paths
    seed: int | None
    config_hash: str
    stats: dict = field(default_factory=dict)   # counts: raw, rejected by limits / collision / decision
    # what positions and headings are computed from (the cache stores these, not xy / heading)
    s: np.ndarray | None = None              # (K, N) own arc length along path ``path_index``
    suggested_s: np.ndarray | None = None    # (S, N)
    paths_heading: np.ndarray | None = None  # (P, M) headings of the smoothed paths
    path_step: float | None = None           # arc-length step of the smoothed paths

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def n(self) -> int:
        return self.xy.shape[1]

    def subset(self, idx: np.ndarray) -> "SampleSet":
        """The samples ``idx`` (e.g. the indices of :func:`irl.learning.redistribution.redistribute`)."""
        idx = np.asarray(idx)
        s = None if self.s is None else self.s[idx]
        return SampleSet(self.key, self.xy[idx], self.speed[idx], self.accel[idx], self.heading[idx],
                         self.decision[idx], self.path_index[idx], self.suggestion_index[idx],
                         self.suggested_speed, self.suggested_xy, self.suggested_path, self.suggested_decision,
                         self.paths_xy, self.seed, self.config_hash, dict(self.stats),
                         s, self.suggested_s, self.paths_heading, self.path_step)

    # stored; xy, heading and suggested_xy are recomputed from the arc lengths on the paths
    _STORED = ("s", "speed", "accel", "decision", "path_index", "suggestion_index", "suggested_s",
               "suggested_speed", "suggested_path", "suggested_decision", "paths_xy", "paths_heading")

    def save(self, path, entry_key: str | None = None) -> None:
        """Write the set as a cache entry named ``entry_key`` (default: its demonstration's key), atomically
        (see :func:`roundabout_env.cache.save_entry`), with the features remembered on it
        (:func:`irl.learning.sample_features.set_features`), so that a cached run does not compute them again."""
        from roundabout_env.cache import save_entry
        if self.s is None or self.suggested_s is None or self.paths_heading is None or self.path_step is None:
            raise ValueError(f"sample set {self.key}: built without arc lengths, cannot be stored")
        arrays = {k: getattr(self, k) for k in self._STORED}
        arrays["decision"], arrays["suggested_decision"] = (np.asarray(a, "U5") for a in
                                                            (self.decision, self.suggested_decision))
        features = []
        for i, ((names, config), f) in enumerate(self.__dict__.get("_features", {}).items()):
            arrays[f"features_{i}"] = f
            features.append({"names": list(names), "config": asdict(config), "code": feature_code()})
        meta = {"key": self.key, "seed": self.seed, "config_hash": self.config_hash, "stats": self.stats,
                "path_step": self.path_step, "features": features}
        save_entry(path, entry_key or self.key, FORMAT_VERSION, arrays, meta)

    @classmethod
    def load(cls, path, entry_key: str | None = None) -> "SampleSet | None":
        """The set stored at ``path`` (as entry ``entry_key``, if given), or None (with a warning) when the entry is
        absent or does not validate. Its stored features are remembered on it if the same feature code
        computed them."""
        from roundabout_env.cache import load_entry
        from roundabout_env.features import FeatureConfig
        found = load_entry(path, entry_key, FORMAT_VERSION, _validate)
        if found is None:
            return None
        a, meta = found
        paths = SmoothPaths(float(meta["path_step"]), a["paths_xy"], a["paths_heading"],
                            np.zeros_like(a["paths_heading"]), np.zeros_like(a["paths_heading"]))
        xy, heading, _ = paths.at(a["path_index"][:, None], a["s"])
        sug_xy = paths.at(a["suggested_path"][:, None], a["suggested_s"])[0]
        ss = cls(meta["key"], xy, a["speed"], a["accel"], heading, a["decision"], a["path_index"],
                 a["suggestion_index"], a["suggested_speed"], sug_xy, a["suggested_path"],
                 a["suggested_decision"], a["paths_xy"], meta["seed"], meta["config_hash"], meta["stats"],
                 a["s"], a["suggested_s"], a["paths_heading"], float(meta["path_step"]))
        memo = {(tuple(f["names"]), FeatureConfig(**f["config"])): a[f"features_{i}"]
                for i, f in enumerate(meta["features"]) if f["code"] == feature_code()}
        if memo:
            ss.__dict__["_features"] = memo
        return ss


@lru_cache(maxsize=None)
def feature_code() -> str:
    """A digest of the feature code's source files: features stored in an entry are used only by the code
    that computed them (the entry's key covers the demonstration, the sampler config and the seed, not this)."""
    from importlib import import_module   # (the package's names `features`, `kinematics` are functions)
    from roundabout_env.cache import file_digest, key_of
    return key_of([file_digest(import_module(f"roundabout_env.{m}").__file__) for m in ("features", "kinematics")])


def _validate(a: dict, meta: dict) -> None:
    """Shapes and index ranges of a stored set agree with each other (else it is not used)."""
    K, N = a["s"].shape
    S, P = len(a["suggested_path"]), len(a["paths_xy"])
    for name, shape in (("speed", (K, N)), ("accel", (K, N)), ("decision", (K,)), ("path_index", (K,)),
                        ("suggestion_index", (K,)), ("suggested_s", (S, N)), ("suggested_speed", (S, N)),
                        ("suggested_decision", (S,)), ("paths_heading", a["paths_xy"].shape[:2])):
        if a[name].shape != shape:
            raise ValueError(f"{name} has shape {a[name].shape}, expected {shape}")
    for name, hi in (("path_index", P), ("suggested_path", P), ("suggestion_index", max(S, 1))):
        if a[name].size and (a[name].min() < 0 or a[name].max() >= hi):
            raise ValueError(f"{name} out of range")
    if not (meta.get("path_step", 0) > 0):
        raise ValueError("no path step")
    for i, f in enumerate(meta["features"]):
        if a[f"features_{i}"].shape != (K, len(f["names"])):
            raise ValueError(f"features_{i} has shape {a[f'features_{i}'].shape}, expected {(K, len(f['names']))}")
