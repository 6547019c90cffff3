"""SampleSet: the proposals for one demonstration, and how a set is stored in the cache and read back.

:func:`irl.sampler.steps.sample` builds one.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from functools import lru_cache
from typing import Callable

import numpy as np

from irl.sampler.smoothing import SmoothPaths

FORMAT_VERSION = 3   # 3: stored uncompressed, with the features computed of the set


# stored; xy, heading and suggested_xy are recomputed from the arc lengths on the paths
_STORED = ("s", "speed", "accel", "decision", "path_index", "suggestion_index", "suggested_s",
           "suggested_speed", "suggested_path", "suggested_decision", "paths_xy", "paths_heading")
_DERIVED = ("xy", "heading", "suggested_xy")
# read from an entry (and checked) only when first used: no feature, fit, metric, table or figure reads them
_DEFERRED = ("speed", "accel", "suggested_s", "suggested_speed")


@dataclass(frozen=True, eq=False)
class SampleSet:
    """K feasible trajectories on a demonstration's N-frame grid, all starting at its initial state.

    A set read from the cache (:meth:`load`) is lazy: its arrays come from the entry when first used, and its
    positions and headings are computed from the arc lengths then, once (:meth:`positions` computes the rows it
    is asked for, without them). It also remembers the features computed of it (:meth:`features`)."""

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

    def __post_init__(self):
        # positions and headings not given: computed from the arc lengths when first used (by __getattr__)
        lazy = [n for n in _DERIVED if self.__dict__[n] is None]
        if lazy and any(self.__dict__[n] is None for n in ("s", "suggested_s", "paths_heading", "path_step")):
            raise ValueError(f"sample set {self.key}: no {', '.join(lazy)} and no arc lengths to compute them from")
        for n in lazy:
            del self.__dict__[n]

    @property
    def _source(self):
        return self.__dict__.get("_entry")

    def __getattr__(self, name: str):
        """A lazy field's value, on its first use (only called for attributes not in the instance)."""
        if name in _STORED and "_entry" in self.__dict__:
            entry = self.__dict__["_entry"]
            self.__dict__[name] = entry[name]
        elif name in ("xy", "heading"):
            self.__dict__["xy"], self.__dict__["heading"] = self._paths.pose_at(self.path_index[:, None], self.s)
        elif name == "suggested_xy":
            self.__dict__[name] = self._paths.pose_at(self.suggested_path[:, None], self.suggested_s)[0]
        else:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return self.__dict__[name]

    def __getstate__(self):   # a lazy set travels whole (its entry stays here)
        return {**{n: getattr(self, n) for n in (f.name for f in fields(self))},
                **({"_features": self.__dict__["_features"]} if "_features" in self.__dict__ else {})}

    @property
    def _paths(self) -> SmoothPaths:
        zeros = np.zeros_like(self.paths_heading)   # curvature and reference station: not needed here
        return SmoothPaths(float(self.path_step), self.paths_xy, self.paths_heading, zeros, zeros)

    def __len__(self) -> int:
        return len(self.path_index)

    @property
    def n(self) -> int:
        return (self.xy if "xy" in self.__dict__ else self.s).shape[1]

    def _rows(self, name: str, idx: np.ndarray) -> np.ndarray:
        """Rows ``idx`` of a stored (K, ...) array, without reading or widening the rest of it."""
        if name in self.__dict__ or self._source is None:
            a = getattr(self, name)
            return None if a is None else a[idx]
        entry = self._source
        return entry.stored(name)[idx].astype(entry.dtype(name))   # float32 rows widened: exact

    def positions(self, idx: np.ndarray | None = None) -> np.ndarray:
        """(len(idx), N, 2) positions of the samples ``idx`` (all: ``xy``), computed for those rows alone."""
        if idx is None or "xy" in self.__dict__:
            return self.xy if idx is None else self.xy[idx]
        idx = np.asarray(idx)
        return self._paths.pose_at(self.path_index[idx][:, None], self._rows("s", idx))[0]

    def features(self, names: tuple[str, ...], config, compute: Callable[[], np.ndarray]) -> np.ndarray:
        """The (K, F) features ``names`` under ``config``: remembered (computed by the sampling worker, stored in
        the entry, or by an earlier call), else ``compute()``, remembered from then on."""
        memo = self.__dict__.setdefault("_features", {})
        key = (tuple(names), config)
        if key not in memo:
            memo[key] = compute()
        return memo[key]

    def remembered_features(self) -> dict:
        """{(names, config): (K, F) features} remembered on this set."""
        return dict(self.__dict__.get("_features", {}))

    def subset(self, idx: np.ndarray) -> "SampleSet":
        """The samples ``idx`` (e.g. the indices of :func:`irl.learning.redistribution.redistribute`)."""
        idx = np.asarray(idx)
        xy, heading = (self.xy[idx], self.heading[idx]) if "xy" in self.__dict__ else (None, None)   # else lazy
        return SampleSet(self.key, xy, self._rows("speed", idx), self._rows("accel", idx), heading,
                         self.decision[idx], self.path_index[idx], self.suggestion_index[idx],
                         self.suggested_speed, self.suggested_xy, self.suggested_path, self.suggested_decision,
                         self.paths_xy, self.seed, self.config_hash, dict(self.stats),
                         self._rows("s", idx), self.suggested_s, self.paths_heading, self.path_step)

    def save(self, path, entry_key: str | None = None) -> None:
        """Write the set as a cache entry named ``entry_key`` (default: its demonstration's key), atomically
        (see :func:`roundabout_env.cache.save_entry`), with the features remembered on it (:meth:`features`), so
        that a cached run does not compute them again."""
        from roundabout_env.cache import save_entry
        if any(getattr(self, n) is None for n in ("s", "suggested_s", "paths_heading", "path_step")):
            raise ValueError(f"sample set {self.key}: built without arc lengths, cannot be stored")
        arrays = {k: getattr(self, k) for k in _STORED}
        arrays["decision"], arrays["suggested_decision"] = (np.asarray(a, "U5") for a in
                                                            (self.decision, self.suggested_decision))
        features = []
        for i, ((names, config), f) in enumerate(self.remembered_features().items()):
            arrays[f"features_{i}"] = f
            features.append({"names": list(names), "config": asdict(config), "code": feature_code()})
        meta = {"key": self.key, "seed": self.seed, "config_hash": self.config_hash, "stats": self.stats,
                "path_step": self.path_step, "features": features}
        save_entry(path, entry_key or self.key, FORMAT_VERSION, arrays, meta)

    @classmethod
    def load(cls, path, entry_key: str | None = None, whole: bool = False) -> "SampleSet | None":
        """The set stored at ``path`` (as entry ``entry_key``, if given), or None (with a warning) when the entry is
        absent or does not validate. Its stored features are remembered on it if the same feature code
        computed them.

        Lazy: every member but the speeds, accelerations and suggestions is read and checked against its CRC-32
        here (a damaged one makes the entry a miss); those, which no study reads (the plots of ``smirl sample``
        do), when first used: a damaged one then raises :class:`roundabout_env.cache.DamagedEntry` and removes
        the entry. Positions and headings are computed when first used, :meth:`positions` for the rows asked.
        ``whole``: every member read (and checked) here, so that the set no longer needs its entry's file (a
        set just sampled into a temporary cache outlives it)."""
        from roundabout_env.cache import open_entry
        from roundabout_env.features import FeatureConfig
        entry = open_entry(path, entry_key, FORMAT_VERSION, _validate, deferred=() if whole else _DEFERRED)
        if entry is None:
            return None
        meta = entry.meta
        ss = object.__new__(cls)   # every array absent: read from the entry (or computed) on first use
        ss.__dict__.update(key=meta["key"], seed=meta["seed"], config_hash=meta["config_hash"], stats=meta["stats"],
                           path_step=float(meta["path_step"]), _entry=entry)
        memo = {(tuple(f["names"]), FeatureConfig(**f["config"])): entry[f"features_{i}"]
                for i, f in enumerate(meta["features"]) if f["code"] == feature_code()}
        if memo:
            ss.__dict__["_features"] = memo
        return ss


# the dataclass leaves the defaults of these fields as class attributes, which would hide a lazy set's missing
# ones from __getattr__; __init__ keeps its own copy of the defaults
for _name in (*_STORED, *_DERIVED):
    if _name in SampleSet.__dict__:
        delattr(SampleSet, _name)


@lru_cache(maxsize=None)
def feature_code() -> str:
    """A digest of the feature code's source files: features stored in an entry are used only by the code
    that computed them (the entry's key covers the demonstration, the sampler config and the seed, not this)."""
    from importlib import import_module   # (the package's names `features`, `kinematics` are functions)
    from roundabout_env.cache import file_digest, key_of
    return key_of([file_digest(import_module(f"roundabout_env.{m}").__file__) for m in ("features", "kinematics")])


def _validate(a, meta: dict) -> None:
    """Shapes and index ranges of a stored set (a :class:`roundabout_env.cache.Entry`) agree with each other (else
    it is not used)."""
    K, N = a.shape("s")
    S, P = a.shape("suggested_path")[0], a.shape("paths_xy")[0]
    for name, shape in (("speed", (K, N)), ("accel", (K, N)), ("decision", (K,)), ("path_index", (K,)),
                        ("suggestion_index", (K,)), ("suggested_s", (S, N)), ("suggested_speed", (S, N)),
                        ("suggested_decision", (S,)), ("paths_heading", a.shape("paths_xy")[:2])):
        if a.shape(name) != shape:
            raise ValueError(f"{name} has shape {a.shape(name)}, expected {shape}")
    for name, hi in (("path_index", P), ("suggested_path", P), ("suggestion_index", max(S, 1))):
        if a[name].size and (a[name].min() < 0 or a[name].max() >= hi):
            raise ValueError(f"{name} out of range")
    if not (meta.get("path_step", 0) > 0):
        raise ValueError("no path step")
    for i, f in enumerate(meta["features"]):
        if a.shape(f"features_{i}") != (K, len(f["names"])):
            raise ValueError(f"features_{i} has shape {a.shape(f'features_{i}')}, expected {(K, len(f['names']))}")
