"""Linear rewards over cost features, saved and loaded as JSON.

Convention used everywhere in the project: every feature is a cost (a mean square over the horizon) and
the reward is

    R(xi) = -theta^T (f(xi) / scale),   theta >= 0,

where ``scale`` are the per-feature normalizers (the maximum of each feature on the training set). The
paper writes R = theta^T f with negative weights; its Table "learned weights" prints |theta| relative to
a_lon, which is what :meth:`LinearReward.normalized_weights` returns.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from roundabout_env.cache import write_text
from roundabout_env.errors import DataError
from roundabout_env.features import ID_FEATURES, FeatureContext, feature_array

FORMAT_VERSION = 1

# The six feature names of the paper (NID uses the first four, ID all six).
PAPER_FEATURES: tuple[str, ...] = ID_FEATURES  # the six features of the paper

_REQUIRED_KEYS = ("format_version", "features", "theta", "scales", "metadata")
# what a saved reward can plausibly hold (weights relative to their scales): anything beyond is a broken file
MAX_WEIGHT = 1e6
MIN_SCALE = 1e-12
LINEAR_TYPE = "irl.model.reward:LinearReward"


def make_metadata(method: str, **fields: Any) -> dict[str, Any]:
    """Metadata for a reward: the method, a UTC creation time and whatever the caller adds
    (data root, scenario, split, config ...)."""
    meta: dict[str, Any] = {"method": method, "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    meta.update(fields)
    return meta


def json_default(obj: Any) -> Any:
    """``json.dumps(default=...)`` for what results and metadata carry: numpy values, paths, sets."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"value {obj!r} of type {type(obj).__name__} is not JSON-serialisable")


def _plain(values) -> str:
    """Values as a user wrote them (no numpy reprs such as np.float64(nan)), shortened."""
    text = json.dumps(values, default=json_default) if not isinstance(values, str) else repr(values)
    return text if len(text) <= 120 else text[:117] + "..."


@dataclass(frozen=True)
class LinearReward:
    """R(xi) = -theta^T (f(xi) / scales), theta >= 0 (features are costs).

    ``names``, ``theta`` and ``scales`` are stored as tuples (immutable, comparable); pass any sequence.
    """

    names: tuple[str, ...]
    theta: tuple[float, ...]
    scales: tuple[float, ...]
    metadata: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        theta = tuple(float(t) for t in np.asarray(self.theta, dtype=float).reshape(-1))
        scales = tuple(float(s) for s in np.asarray(self.scales, dtype=float).reshape(-1))
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate feature names in {names}")
        if not (len(names) == len(theta) == len(scales)):
            raise ValueError(f"{len(names)} names, {len(theta)} weights and {len(scales)} scales: lengths must agree")
        bad = [n for n, t in zip(names, theta) if not (math.isfinite(t) and t >= 0.0)]
        if bad:
            raise ValueError(f"weights must be finite and >= 0 (features are costs); bad for {bad}: {list(theta)}")
        bad = [n for n, s, t in zip(names, scales, theta) if not (math.isfinite(s) and s > 0.0 and math.isfinite(t / s))]
        if bad:
            raise ValueError(f"scales must be finite and > 0 (and theta / scale finite); bad for {bad}: {list(scales)}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "scales", scales)
        object.__setattr__(self, "metadata", dict(self.metadata))

    @property
    def n_features(self) -> int:
        return len(self.names)

    @property
    def theta_array(self) -> np.ndarray:
        return np.asarray(self.theta, dtype=np.float64)

    @property
    def scales_array(self) -> np.ndarray:
        return np.asarray(self.scales, dtype=np.float64)

    def __call__(self, features):
        """Rewards of raw (un-normalised) feature arrays (..., F) -> (...). numpy in, numpy out; torch in,
        torch out (differentiable, same dtype and device)."""
        torch = sys.modules.get("torch")   # no tensor exists before torch is imported (numpy use never imports it)
        is_torch = torch is not None and isinstance(features, torch.Tensor)
        if not is_torch:
            features = np.asarray(features, dtype=np.float64)
        if features.ndim == 0 or features.shape[-1] != self.n_features:
            raise ValueError(
                f"features of shape {tuple(features.shape)}: the last axis must hold the reward's "
                f"{self.n_features} features {self.names}"
            )
        w = self.theta_array / self.scales_array  # fold the normalizers into the weights
        if is_torch:
            return -(features @ torch.as_tensor(w, dtype=features.dtype, device=features.device))
        return -(features @ w)

    def score(self, xy: np.ndarray, context: FeatureContext, features: np.ndarray | None = None) -> np.ndarray:
        """(K,) rewards of (K, N, 2) trajectories of one scene (the :class:`~irl.learning.trainer.Reward`
        protocol); ``features`` (K, F), the raw features of the same trajectories, skip their computation."""
        if features is None:
            features = feature_array(np.asarray(xy, dtype=np.float64), context, self.names)
        return np.asarray(self(np.asarray(features, dtype=np.float64)), dtype=np.float64)

    def normalized_weights(self) -> dict[str, float]:
        """Weights relative to a_lon (= 1), as the paper prints them; relative to the largest weight when
        a_lon is absent or zero. All zeros stay zeros."""
        theta = self.theta_array
        if "a_lon" in self.names and theta[self.names.index("a_lon")] > 0:
            ref = theta[self.names.index("a_lon")]
        else:
            ref = theta.max() if theta.size else 0.0
        if ref <= 0:
            return {n: 0.0 for n in self.names}
        return {n: float(t / ref) for n, t in zip(self.names, theta)}

    def to_dict(self) -> dict[str, Any]:
        return {
            "format_version": FORMAT_VERSION,
            "features": list(self.names),
            "theta": list(self.theta),
            "scales": list(self.scales),
            "normalized_weights": self.normalized_weights(),  # informative only; ignored on load
            "reward_type": LINEAR_TYPE,
            "metadata": dict(self.metadata),
        }

    def save(self, path: str | Path) -> Path:
        """Write the reward as pretty JSON with sorted keys (stable diffs). Returns the path."""
        path = Path(path)
        text = json.dumps(self.to_dict(), indent=2, sort_keys=True, default=json_default, allow_nan=False)
        return write_text(path, text + "\n")

    @classmethod
    def load(cls, path: str | Path, known_features: Iterable[str] | None = PAPER_FEATURES) -> "LinearReward":
        """Read a reward saved by :meth:`save`. Raises DataError (naming the file) on a missing or malformed
        file, another format version, a missing key, or feature names outside ``known_features``
        (pass None to accept any name)."""
        path = Path(path)
        data = read_reward_json(path)
        if "format_version" not in data:
            raise DataError(path, "missing key 'format_version' (not a LinearReward file?)")
        if data["format_version"] != FORMAT_VERSION:
            raise DataError(
                path, f"reward file format version {data['format_version']!r}, this code reads version {FORMAT_VERSION}"
            )
        missing = [k for k in _REQUIRED_KEYS if k not in data]
        if missing:
            raise DataError(path, f"missing key(s) {missing}")
        names = data["features"]
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise DataError(path, f"'features' must be a list of names, found {names!r}")
        if known_features is not None:
            known = set(known_features)
            unknown = [n for n in names if n not in known]
            if unknown:
                raise DataError(path, f"unknown feature name(s) {unknown}; known: {sorted(known)}")
        if not names:
            raise DataError(path, "'features' is empty: a reward needs at least one feature")
        if not isinstance(data["metadata"], dict):
            raise DataError(path, "'metadata' must be a JSON object")
        for key in ("theta", "scales"):
            values = data[key]
            if not isinstance(values, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                       for v in values):
                raise DataError(path, f"{key!r} must be a flat list of numbers, found {_plain(values)}")
            if len(values) != len(names):
                raise DataError(path, f"{key!r} has {len(values)} values for {len(names)} features")
        theta, scales = np.asarray(data["theta"], float), np.asarray(data["scales"], float)
        if not (np.isfinite(scales).all() and (scales >= MIN_SCALE).all()):
            raise DataError(path, f"'scales' must be finite and >= {MIN_SCALE:g}, found {_plain(data['scales'])}")
        if not (np.isfinite(theta).all() and (np.abs(theta) <= MAX_WEIGHT).all()):
            raise DataError(path, f"'theta' must be finite with |theta| <= {MAX_WEIGHT:g}, found {_plain(data['theta'])}")
        if not (theta != 0).any():
            raise DataError(path, "'theta' is all zeros: such a reward scores every trajectory alike")
        try:
            return cls(names=names, theta=data["theta"], scales=data["scales"], metadata=data["metadata"])
        except (ValueError, TypeError) as exc:
            raise DataError(path, str(exc)) from None


def read_reward_json(path: Path) -> dict:
    """The JSON object of a reward file; DataError naming the file when it is missing, unreadable, not JSON
    or not an object (every reward type's ``load`` starts here)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(path, "reward file not found") from None
    except OSError as exc:
        raise DataError(path, f"cannot read reward file: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(path, f"not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise DataError(path, f"expected a JSON object, found {type(data).__name__}")
    return data


def load_reward(path: str | Path):
    """Any reward saved by its own ``save(path)``: the JSON file names its class (``"reward_type":
    "module:QualName"``, a LinearReward when absent), whose ``load(path)`` reads it (a network reads its
    torch state from the file the JSON names)."""
    path = Path(path)
    kind = read_reward_json(path).get("reward_type", LINEAR_TYPE)
    if kind == LINEAR_TYPE:
        return LinearReward.load(path)
    module, _, name = str(kind).partition(":")
    try:
        import importlib
        cls = importlib.import_module(module)
        for part in name.split("."):
            cls = getattr(cls, part)
    except (ImportError, AttributeError) as exc:
        raise DataError(path, f"reward_type {kind!r} cannot be imported: {exc}") from None
    return cls.load(path)
