"""The reward features of the paper (section III-B), one batched implementation.

Every consumer (demonstrations, sampler proposals, SMIRL, CIOC, Opt-IRL, GCL and
the Gymnasium environment) evaluates features here, on a ``(K, N, 2)`` batch of
position series on the 0.1 s grid. The computation is float64 torch and keeps the
autograd graph, so CIOC and Opt-IRL can take gradients and Hessians with respect
to positions through it.

Kinematics are the project's Savitzky-Golay operators
(:func:`roundabout_env.kinematics.savgol_operators`) applied as matrices, i.e.
exactly :func:`roundabout_env.kinematics.kinematics`, with the division by the
speed guarded smoothly instead of by ``max``. Lengths that can vanish (speed, distance,
arc-length steps) are evaluated as |x|^2 / sqrt(|x|^2 + eps^2), which is smooth, exact at 0 and
within eps^2 / (2|x|) of |x| elsewhere, so that Hessians exist at standstill and on collision.

All features are costs (mean squares or mean proximities over the horizon):

===============  ==========================================================
``a_lon``        mean a_lon^2, a_lon = (v . a) / |v|
``j_lon``        mean j_lon^2 over the N-1 backward differences of a_lon / dt
``a_lat``        mean a_lat^2, a_lat = (v x a) / |v|
``v_des``        mean (|v| - v_des)^2, v_des the map's speed limit
``fut_dist``     mean_t exp(-min_{tau in [0, tau_p]} |dp(t) + dv(t) tau| / dist_scale)
``fut_int_dist`` mean_t exp(-min_{tau in [0, tau_p]} |ds(t) - dspeed(t) tau| / int_dist_scale)
===============  ==========================================================

For the interaction features both vehicles keep their velocity (fut_dist) or their
speed along their own paths (fut_int_dist) from t on; the minima have closed forms.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
import torch

from roundabout_env.kinematics import DT, along_across, savgol_operators

if TYPE_CHECKING:
    from irl.data.demonstrations import Demonstration

NID_FEATURES: tuple[str, ...] = ("a_lon", "j_lon", "a_lat", "v_des")
ID_FEATURES: tuple[str, ...] = NID_FEATURES + ("fut_dist", "fut_int_dist")

_DTYPE = torch.float64
# Guards that keep square roots differentiable (twice) where a length vanishes.
_EPS_DIST = 1e-3     # m; a collision course has d = 0 exactly, where |.| has no gradient
_EPS_LENGTH = 1e-3   # m, the dataset's position resolution; standing still gives 0-length steps


@dataclass(frozen=True)
class FeatureConfig:
    """Parameters of the features; the defaults are the paper's."""

    tau_predict: float = 1.0     # s, prediction horizon of the interaction features
    dist_scale: float = 1.0      # m, fut_dist = exp(-d / dist_scale) (paper: exp(-d))
    int_dist_scale: float = 1.0  # m, fut_int_dist = exp(-|ds| / int_dist_scale)
    # m/s; a_lon and a_lat divide by sqrt(|v|^2 + eps^2) and the speed is |v|^2 / sqrt(|v|^2 + eps^2),
    # smooth at standstill (the numpy kinematics divide by max(|v|, 1e-3), the same scale)
    speed_eps: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("tau_predict", "dist_scale", "int_dist_scale", "speed_eps"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"FeatureConfig.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True, eq=False)
class FeatureContext:
    """What the features need besides the ego positions; shared by all K trajectories of a batch."""

    v_des: float                         # m/s, the map's speed limit
    other_xy: np.ndarray | None = None   # (N, 2) the interacting vehicle's recorded positions
    other_s: np.ndarray | None = None    # (N,) its arc length left to the conflict point
    ego_s0: float | None = None          # m, the ego's arc length to the conflict point at frame 0

    def __post_init__(self) -> None:
        if not np.isfinite(self.v_des):
            raise ValueError(f"FeatureContext.v_des must be finite, got {self.v_des!r}")
        object.__setattr__(self, "v_des", float(self.v_des))
        if self.other_xy is not None:
            xy = np.asarray(self.other_xy, dtype=float)
            if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2:
                raise ValueError(f"FeatureContext.other_xy must have shape (N, 2), got {xy.shape}")
            if not np.isfinite(xy).all():
                raise ValueError("FeatureContext.other_xy contains non-finite positions")
            object.__setattr__(self, "other_xy", xy)
        if self.other_s is not None:
            s = np.asarray(self.other_s, dtype=float)
            if s.ndim != 1:
                raise ValueError(f"FeatureContext.other_s must have shape (N,), got {s.shape}")
            if not np.isfinite(s).all():
                raise ValueError("FeatureContext.other_s contains non-finite values")
            object.__setattr__(self, "other_s", s)
        if self.other_xy is not None and self.other_s is not None and len(self.other_xy) != len(self.other_s):
            raise ValueError(f"FeatureContext.other_xy has {len(self.other_xy)} frames but other_s has "
                             f"{len(self.other_s)}")
        if self.ego_s0 is not None:
            if not np.isfinite(self.ego_s0):
                raise ValueError(f"FeatureContext.ego_s0 must be finite, got {self.ego_s0!r}")
            object.__setattr__(self, "ego_s0", float(self.ego_s0))

    @classmethod
    def of(cls, demo: "Demonstration") -> "FeatureContext":
        """The context of a demonstration: its speed limit and, for an ID pair, the other vehicle."""
        inter = demo.interaction
        if inter is None:
            return cls(v_des=demo.v_des)
        return cls(v_des=demo.v_des, other_xy=inter.other_xy, other_s=inter.other_s, ego_s0=inter.ego_s0)


@dataclass(frozen=True, eq=False)
class BatchKinematics:
    """Savitzky-Golay kinematics of a (K, N, 2) batch as torch tensors (graph kept)."""

    xy: torch.Tensor      # (K, N, 2) the positions given (not smoothed)
    vel: torch.Tensor     # (K, N, 2)
    acc: torch.Tensor     # (K, N, 2)
    speed: torch.Tensor   # (K, N) |v|^2 / sqrt(|v|^2 + eps^2): |v| while moving, smooth at standstill
    a_lon: torch.Tensor   # (K, N)
    a_lat: torch.Tensor   # (K, N)
    j_lon: torch.Tensor   # (K, N-1)


@lru_cache(maxsize=512)
def _torch_operators(n: int) -> torch.Tensor:
    """[S1; S2] of savgol_operators(n) stacked as one (2n, n) float64 tensor, cached like the numpy ones."""
    _, s1, s2 = savgol_operators(n)
    return torch.as_tensor(np.concatenate([s1, s2]), dtype=_DTYPE)


def _as_batch(xy: np.ndarray | torch.Tensor) -> tuple[torch.Tensor, bool]:
    """(K, N, 2) float64 tensor and whether the input was a single (N, 2) series."""
    # numpy input is copied: torch cannot wrap read-only arrays, and the caller's array stays untouched
    t = xy.to(_DTYPE) if isinstance(xy, torch.Tensor) else torch.as_tensor(np.array(xy, dtype=float))
    if t.ndim == 2:
        t, single = t.unsqueeze(0), True
    else:
        single = False
    if t.ndim != 3 or t.shape[-1] != 2:
        raise ValueError(f"positions must have shape (K, N, 2) or (N, 2), got {tuple(t.shape)}")
    if t.shape[1] < 2:
        raise ValueError(f"need at least 2 positions per trajectory, got N = {t.shape[1]}")
    return t, single


def batch_kinematics(xy: np.ndarray | torch.Tensor, config: FeatureConfig = FeatureConfig()) -> BatchKinematics:
    """Kinematics of a (K, N, 2) (or (N, 2), then K = 1) batch; differentiable in ``xy``."""
    xy, _ = _as_batch(xy)
    k, n, _ = xy.shape
    # one (2n, n) @ (n, 2K) product is ~4x faster than K batched (n, n) @ (n, 2) ones
    both = (_torch_operators(n) @ xy.transpose(0, 1).reshape(n, 2 * k)).reshape(2, n, k, 2).transpose(1, 2)
    vel, acc = both[0], both[1]
    sq = (vel * vel).sum(-1)
    root = torch.sqrt(sq + config.speed_eps ** 2)  # the guarded |v| that a_lon and a_lat divide by
    speed = sq / root
    a_lon, a_lat = along_across(vel, acc, root)
    j_lon = torch.diff(a_lon, dim=-1) / DT
    return BatchKinematics(xy, vel, acc, speed, a_lon, a_lat, j_lon)


def _smooth_length(v: torch.Tensor, eps: float) -> torch.Tensor:
    """|v|^2 / sqrt(|v|^2 + eps^2) over the last axis: smooth, exactly 0 at v = 0 and within
    eps^2 / (2|v|) of |v| elsewhere (no offset, unlike sqrt(|v|^2 + eps^2))."""
    sq = (v * v).sum(-1)
    return sq / torch.sqrt(sq + eps * eps)


# --- per-step terms: each returns (K, N), the feature is their mean over N -----------------------

def _term_a_lon(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> torch.Tensor:
    return kin.a_lon ** 2


def _term_a_lat(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> torch.Tensor:
    return kin.a_lat ** 2


def _term_j_lon(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> torch.Tensor:
    # N-1 jerks spread over N steps: none at step 0 (no previous a_lon), the others scaled by
    # N/(N-1) so that the mean over N steps is the mean over the N-1 differences.
    n = kin.a_lon.shape[-1]
    j2 = kin.j_lon ** 2 * (n / (n - 1))
    return torch.cat([torch.zeros_like(j2[..., :1]), j2], dim=-1)


def _term_v_des(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> torch.Tensor:
    return (kin.speed - ctx.v_des) ** 2


def _other_kinematics(ctx: FeatureContext, n: int, cfg: FeatureConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(positions (N, 2), velocity (N, 2), speed (N,)) of the other vehicle, constants of the graph."""
    if len(ctx.other_xy) != n:
        raise ValueError(f"FeatureContext.other_xy has {len(ctx.other_xy)} frames but the trajectories have N = {n}")
    p = torch.as_tensor(ctx.other_xy, dtype=_DTYPE)
    v = _torch_operators(n)[:n] @ p
    return p, v, _smooth_length(v, cfg.speed_eps)


def _term_fut_dist(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> torch.Tensor:
    p_o, v_o, _ = _other_kinematics(ctx, kin.xy.shape[1], cfg)
    dp = kin.xy - p_o                     # (K, N, 2)
    dv = kin.vel - v_o
    # |dp + dv tau| is minimal at tau* = -dp.dv / |dv|^2, clamped to the horizon; dv = 0 gives tau* = 0.
    dv2 = (dv * dv).sum(-1)
    tau = torch.clamp(-(dp * dv).sum(-1) / (dv2 + 1e-12), 0.0, cfg.tau_predict)
    d = _smooth_length(dp + dv * tau.unsqueeze(-1), _EPS_DIST)
    return torch.exp(-d / cfg.dist_scale)


def _ego_remaining(kin: BatchKinematics, ego_s0: float) -> torch.Tensor:
    """(K, N) ego arc length left to the conflict point: ego_s0 minus the distance driven since frame 0."""
    step = torch.diff(kin.xy, dim=1)
    seg = _smooth_length(step, _EPS_LENGTH)  # a standing vehicle adds exactly nothing
    driven = torch.cat([torch.zeros_like(seg[:, :1]), torch.cumsum(seg, dim=1)], dim=1)
    return ego_s0 - driven


def _term_fut_int_dist(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> torch.Tensor:
    n = kin.xy.shape[1]
    _, _, speed_o = _other_kinematics(ctx, n, cfg)
    if len(ctx.other_s) != n:
        raise ValueError(f"FeatureContext.other_s has {len(ctx.other_s)} frames but the trajectories have N = {n}")
    s_o = torch.as_tensor(ctx.other_s, dtype=_DTYPE)
    # g(tau) = (s_e - s_o) - (speed_e - speed_o) tau is linear: min |g| over [0, tau_p] is 0 if g changes
    # sign on the horizon, else the smaller end value.
    g0 = _ego_remaining(kin, ctx.ego_s0) - s_o
    g1 = g0 - (kin.speed - speed_o) * cfg.tau_predict
    gap = torch.where(g0 * g1 <= 0, torch.zeros_like(g0), torch.minimum(g0.abs(), g1.abs()))
    return torch.exp(-gap / cfg.int_dist_scale)


_TERMS: dict[str, Callable[[BatchKinematics, FeatureContext, FeatureConfig], torch.Tensor]] = {
    "a_lon": _term_a_lon, "j_lon": _term_j_lon, "a_lat": _term_a_lat, "v_des": _term_v_des,
    "fut_dist": _term_fut_dist, "fut_int_dist": _term_fut_int_dist,
}
_NEEDS: dict[str, tuple[str, ...]] = {"fut_dist": ("other_xy",), "fut_int_dist": ("other_xy", "other_s", "ego_s0")}


def _check(names: Sequence[str], context: FeatureContext) -> tuple[str, ...]:
    if isinstance(names, str):
        names = (names,)
    names = tuple(names)
    if not names:
        raise ValueError("no feature names given")
    for name in names:
        if name not in _TERMS:
            raise ValueError(f"unknown feature {name!r}; known features: {', '.join(_TERMS)}")
        for needed in _NEEDS.get(name, ()):
            if getattr(context, needed) is None:
                raise ValueError(f"feature {name!r} needs FeatureContext.{needed}, which is None "
                                 "(an interaction feature on a demonstration without interaction?)")
    return names


def per_step_terms(xy: np.ndarray | torch.Tensor, context: FeatureContext, names: Sequence[str],
                   config: FeatureConfig = FeatureConfig()) -> torch.Tensor:
    """Per-step terms, (K, N, F) (or (N, F) for one (N, 2) series), whose mean over N is the features.

    The j_lon column is 0 at step 0 and j_lon^2 * N/(N-1) after it (see ``_term_j_lon``).
    """
    names = _check(names, context)
    batch, single = _as_batch(xy)
    kin = batch_kinematics(batch, config)
    terms = torch.stack([_TERMS[name](kin, context, config) for name in names], dim=-1)
    return terms[0] if single else terms


def compute_features(xy: np.ndarray | torch.Tensor, context: FeatureContext, names: Sequence[str],
                     config: FeatureConfig = FeatureConfig()) -> torch.Tensor:
    """Features (K, F) of a (K, N, 2) batch, or (F,) of one (N, 2) series; differentiable in ``xy``."""
    return per_step_terms(xy, context, names, config).mean(dim=-2)


def feature_array(xy: np.ndarray | torch.Tensor, context: FeatureContext, names: Sequence[str],
                  config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """:func:`compute_features` as a numpy array, without building a graph."""
    with torch.no_grad():
        return compute_features(xy, context, names, config).numpy().copy()


# --- normalisation -------------------------------------------------------------------------------

def fit_scales(f_demo: np.ndarray | torch.Tensor, min_scale: float = 1e-12) -> np.ndarray:
    """The normalizers every method divides its features by: each feature's maximum |f| over the training
    demonstrations (paper, III-B), ``f_demo`` of shape (..., F).

    A feature whose maximum is below ``min_scale`` (never active on the training set, e.g. an interaction
    term that is always ~0) keeps scale 1 rather than dividing by ~0.
    """
    f = np.asarray(f_demo.detach().numpy() if isinstance(f_demo, torch.Tensor) else f_demo, dtype=np.float64)
    if f.ndim < 1 or f.size == 0:
        raise ValueError(f"cannot fit scales on an empty feature set (shape {f.shape})")
    f = f.reshape(-1, f.shape[-1])
    if not np.isfinite(f).all():
        bad = np.flatnonzero(~np.isfinite(f).all(axis=1))
        raise ValueError(f"cannot fit scales on non-finite features (rows {bad[:10].tolist()})")
    top = np.abs(f).max(axis=0)
    return np.where(top > min_scale, top, 1.0)
