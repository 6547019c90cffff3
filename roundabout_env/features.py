"""The reward features of the paper (section III-B), one batched implementation.

Every consumer (demonstrations, sampler proposals, SMIRL, CIOC, Opt-IRL, GCL and
the Gymnasium environment) evaluates features here, on a ``(K, N, 2)`` batch of
position series on the 0.1 s grid. The same code runs on torch float64 tensors, keeping the
autograd graph (:func:`compute_features`, :func:`per_step_terms`: CIOC and Opt-IRL take gradients
and Hessians with respect to positions through it), and on numpy arrays (:func:`feature_array` of
numpy positions, and :func:`step_terms` / :func:`window_step_terms`, the environment's per-step
hot path, which computes only the rows of the last frame).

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

import sys
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Callable, NamedTuple, Sequence

import numpy as np

from roundabout_env.kinematics import DT, along_across, apply_operator, savgol_operators

if TYPE_CHECKING:
    import torch

    from roundabout_env.episode import Episode

# The one table of feature names: the non-interactive ones, the interaction ones, and ID = both.
NID_FEATURES: tuple[str, ...] = ("a_lon", "j_lon", "a_lat", "v_des")
INTERACTION_FEATURES: tuple[str, ...] = ("fut_dist", "fut_int_dist")
ID_FEATURES: tuple[str, ...] = NID_FEATURES + INTERACTION_FEATURES
FEATURE_WINDOW = 21   # frames (2 s) of driven history the per-step terms of a live trajectory are computed on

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

    def window(self, lo: int, hi: int, driven: float = 0.0) -> "FeatureContext":
        """The context of frames lo..hi-1, the ego having driven ``driven`` metres before frame lo."""
        return FeatureContext(
            v_des=self.v_des, other_xy=None if self.other_xy is None else self.other_xy[lo:hi],
            other_s=None if self.other_s is None else self.other_s[lo:hi],
            ego_s0=None if self.ego_s0 is None else self.ego_s0 - driven)

    @classmethod
    def of(cls, demo: "Episode") -> "FeatureContext":
        """The context of a demonstration: its speed limit and, for an ID pair, the other vehicle."""
        inter = demo.interaction
        if inter is None:
            return cls(v_des=demo.v_des)
        return cls(v_des=demo.v_des, other_xy=inter.other_xy, other_s=inter.other_s, ego_s0=inter.ego_s0)


Array = "np.ndarray | torch.Tensor"


def _torch():
    """torch, imported on first use: its import is a third of every command's start-up, and numpy positions
    (the sampler, the env's step, SMIRL) never need it."""
    import torch
    return torch


def _is_tensor(x) -> bool:
    torch = sys.modules.get("torch")   # no tensor exists before torch is imported
    return torch is not None and isinstance(x, torch.Tensor)


def _xp(x):
    """The array module of ``x``: the same code below runs on numpy (the env's step) and torch (learners)."""
    return _torch() if _is_tensor(x) else np


def _cat(parts, axis: int):
    return _torch().cat(parts, dim=axis) if _is_tensor(parts[0]) else np.concatenate(parts, axis=axis)


class BatchKinematics(NamedTuple):
    """Savitzky-Golay kinematics of a (K, N, 2) batch, at frames ``lo``..N-1 (numpy arrays or torch
    tensors with the graph kept). A tuple: the env builds one per step, and tuples are cheap to build."""

    xy: Array             # (K, N, 2) the positions given (not smoothed), all frames
    vel: Array            # (K, N-lo, 2)
    acc: Array            # (K, N-lo, 2)
    speed: Array          # (K, N-lo) |v|^2 / sqrt(|v|^2 + eps^2): |v| while moving, smooth at standstill
    a_lon: Array          # (K, N-lo)
    a_lat: Array          # (K, N-lo)
    j_lon: Array          # (K, N-lo-1)
    lo: int = 0           # first frame the rows above describe

    @property
    def n(self) -> int:
        return self.xy.shape[1]


@lru_cache(maxsize=1024)
def _operators(n: int, lo: int, backend: str):
    """[S1[lo:]; S2[lo:]] of savgol_operators(n) as one (2(n-lo), n) float64 array (numpy or torch), cached."""
    _, s1, s2 = savgol_operators(n)
    both = np.ascontiguousarray(np.concatenate([s1[lo:], s2[lo:]]))
    both.setflags(write=False)
    return _torch().as_tensor(both.copy(), dtype=_torch().float64) if backend == "torch" else both


def _ops_for(x, n: int, lo: int = 0):
    return _operators(n, lo, "torch" if _is_tensor(x) else "numpy")


def _apply(op: Array, x: Array) -> Array:
    """``op @ x``: torch's product (the same bits at any thread count), numpy's in a fixed order
    (:func:`~roundabout_env.kinematics.apply_operator`; BLAS's depends on the thread count)."""
    return op @ x if _is_tensor(x) else apply_operator(op, x)


def _as_batch(xy: Array, backend: str = "torch") -> tuple[Array, bool]:
    """(K, N, 2) float64 array (torch tensor for ``backend="torch"``) and whether the input was one (N, 2)
    series."""
    if backend == "torch":
        # numpy input is copied: torch cannot wrap read-only arrays, and the caller's array stays untouched
        torch = _torch()
        t = xy.to(torch.float64) if isinstance(xy, torch.Tensor) else torch.as_tensor(np.array(xy, dtype=float))
    else:
        t = np.asarray(xy, dtype=np.float64)
    single = t.ndim == 2
    if single:
        t = t[None]
    if t.ndim != 3 or t.shape[-1] != 2:
        raise ValueError(f"positions must have shape (K, N, 2) or (N, 2), got {tuple(t.shape)}")
    if t.shape[1] < 2:
        raise ValueError(f"need at least 2 positions per trajectory, got N = {t.shape[1]}")
    return t, single


def _kinematics(xy: Array, config: FeatureConfig, lo: int = 0) -> BatchKinematics:
    xp = _xp(xy)
    k, n, _ = xy.shape
    m = n - lo
    ops = _ops_for(xy, n, lo)
    if k == 1:   # the env's step: one small product, no reshapes
        both = _apply(ops, xy[0])
        vel, acc = both[None, :m], both[None, m:]
    else:        # one (2m, n) @ (n, 2K) product is ~4x faster than K batched (n, n) @ (n, 2) ones
        flat = xy.transpose(0, 1).reshape(n, 2 * k) if xp is not np else xy.transpose(1, 0, 2).reshape(n, 2 * k)
        both = _apply(ops, flat).reshape(2, m, k, 2)
        both = both.transpose(1, 2) if xp is not np else both.transpose(0, 2, 1, 3)
        vel, acc = both[0], both[1]
    # component-wise, not .sum(-1): vel is a strided view of the product, over which a reduction is slow
    # (the same two additions, so the same bits)
    sq = vel[..., 0] * vel[..., 0] + vel[..., 1] * vel[..., 1]
    root = xp.sqrt(sq + config.speed_eps ** 2)  # the guarded |v| that a_lon and a_lat divide by
    speed = sq / root
    a_lon, a_lat = along_across(vel, acc, root)
    j_lon = (a_lon[..., 1:] - a_lon[..., :-1]) / DT
    return BatchKinematics(xy, vel, acc, speed, a_lon, a_lat, j_lon, lo)


def batch_kinematics(xy: Array, config: FeatureConfig = FeatureConfig()) -> BatchKinematics:
    """Kinematics of a (K, N, 2) (or (N, 2), then K = 1) batch as torch tensors; differentiable in ``xy``."""
    return _kinematics(_as_batch(xy)[0], config)


def _smooth_length(v: Array, eps: float) -> Array:
    """|v|^2 / sqrt(|v|^2 + eps^2) over the last axis: smooth, exactly 0 at v = 0 and within
    eps^2 / (2|v|) of |v| elsewhere (no offset, unlike sqrt(|v|^2 + eps^2))."""
    sq = (v * v).sum(-1)
    return sq / _xp(v).sqrt(sq + eps * eps)


# --- per-step terms: each returns its rows up to frame N-1 (K, N-lo); the feature is their mean over N -----

def _term_a_lon(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> Array:
    return kin.a_lon ** 2


def _term_a_lat(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> Array:
    return kin.a_lat ** 2


def _term_j_lon(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> Array:
    # N-1 jerks spread over N steps: none at step 0 (no previous a_lon), the others scaled by
    # N/(N-1) so that the mean over N steps is the mean over the N-1 differences. For lo > 0 the
    # rows are frames lo+1..N-1 (the frame before lo has no a_lon here; the caller does not ask for it).
    n = kin.n
    j2 = kin.j_lon ** 2 * (n / (n - 1))
    return _cat([_xp(j2).zeros_like(kin.a_lon[..., :1]), j2], -1) if kin.lo == 0 else j2


def _term_v_des(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> Array:
    return (kin.speed - ctx.v_des) ** 2


def _other_kinematics(ctx: FeatureContext, kin: BatchKinematics, cfg: FeatureConfig) -> tuple[Array, Array, Array]:
    """(positions (N-lo, 2), velocity (N-lo, 2), speed (N-lo,)) of the other vehicle, constants of the graph."""
    n, lo = kin.n, kin.lo
    if len(ctx.other_xy) != n:
        raise ValueError(f"FeatureContext.other_xy has {len(ctx.other_xy)} frames but the trajectories have N = {n}")
    p = _torch().as_tensor(ctx.other_xy, dtype=_torch().float64) if _is_tensor(kin.xy) else ctx.other_xy
    v = _apply(_ops_for(kin.xy, n, lo)[: n - lo], p)
    return p[lo:], v, _smooth_length(v, cfg.speed_eps)


def _term_fut_dist(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> Array:
    xp = _xp(kin.xy)
    p_o, v_o, _ = _other_kinematics(ctx, kin, cfg)
    dp = kin.xy[:, kin.lo:] - p_o                     # (K, N-lo, 2)
    dv = kin.vel - v_o
    # |dp + dv tau| is minimal at tau* = -dp.dv / |dv|^2, clamped to the horizon; dv = 0 gives tau* = 0.
    dv2 = (dv * dv).sum(-1)
    tau = xp.clip(-(dp * dv).sum(-1) / (dv2 + 1e-12), 0.0, cfg.tau_predict)
    d = _smooth_length(dp + dv * tau[..., None], _EPS_DIST)
    return xp.exp(-d / cfg.dist_scale)


def _ego_remaining(kin: BatchKinematics, ego_s0: float) -> Array:
    """(K, N-lo) ego arc length left to the conflict point: ego_s0 minus the distance driven since frame 0."""
    xp = _xp(kin.xy)
    seg = _smooth_length(kin.xy[:, 1:] - kin.xy[:, :-1], _EPS_LENGTH)  # a standing vehicle adds exactly nothing
    driven = _cat([xp.zeros_like(seg[:, :1]), xp.cumsum(seg, 1)], 1)
    return ego_s0 - driven[:, kin.lo:]


def _term_fut_int_dist(kin: BatchKinematics, ctx: FeatureContext, cfg: FeatureConfig) -> Array:
    xp = _xp(kin.xy)
    _, _, speed_o = _other_kinematics(ctx, kin, cfg)
    if len(ctx.other_s) != kin.n:
        raise ValueError(f"FeatureContext.other_s has {len(ctx.other_s)} frames but the trajectories have N = {kin.n}")
    s_o = xp.as_tensor(ctx.other_s, dtype=xp.float64) if xp is not np else ctx.other_s
    # g(tau) = (s_e - s_o) - (speed_e - speed_o) tau is linear: min |g| over [0, tau_p] is 0 if g changes
    # sign on the horizon, else the smaller end value.
    g0 = _ego_remaining(kin, ctx.ego_s0) - s_o[kin.lo:]
    g1 = g0 - (kin.speed - speed_o) * cfg.tau_predict
    gap = xp.where(g0 * g1 <= 0, xp.zeros_like(g0), xp.minimum(xp.abs(g0), xp.abs(g1)))
    return xp.exp(-gap / cfg.int_dist_scale)


_TERMS: dict[str, Callable[[BatchKinematics, FeatureContext, FeatureConfig], Array]] = {
    "a_lon": _term_a_lon, "j_lon": _term_j_lon, "a_lat": _term_a_lat, "v_des": _term_v_des,
    "fut_dist": _term_fut_dist, "fut_int_dist": _term_fut_int_dist,
}
_NEEDS: dict[str, tuple[str, ...]] = {"fut_dist": ("other_xy",), "fut_int_dist": ("other_xy", "other_s", "ego_s0")}


def _check(names: Sequence[str], context: FeatureContext) -> tuple[str, ...]:
    if isinstance(names, str):
        names = (names,)
    return _checked(tuple(names), context.other_xy is not None, context.other_s is not None,
                    context.ego_s0 is not None)


@lru_cache(maxsize=256)
def _checked(names: tuple[str, ...], *present: bool) -> tuple[str, ...]:
    context = dict(zip(("other_xy", "other_s", "ego_s0"), present))
    if not names:
        raise ValueError("no feature names given")
    for name in names:
        if name not in _TERMS:
            raise ValueError(f"unknown feature {name!r}; known features: {', '.join(_TERMS)}")
        for needed in _NEEDS.get(name, ()):
            if not context[needed]:
                raise ValueError(f"feature {name!r} needs FeatureContext.{needed}, which is None "
                                 "(an interaction feature on a demonstration without interaction?)")
    return names


def _terms(batch: Array, context: FeatureContext, names: tuple[str, ...], config: FeatureConfig,
           first: int = 0) -> Array:
    """(K, N-first, F) per-step terms at frames first..N-1 of a (K, N, 2) batch (numpy or torch)."""
    lo = max(first - 1, 0)   # j_lon at ``first`` needs a_lon one frame earlier
    kin = _kinematics(batch, config, lo)
    m = batch.shape[1] - first   # every term's rows end at frame N-1: keep the last m
    if _is_tensor(batch):
        return _torch().stack([_TERMS[name](kin, context, config)[:, -m:] for name in names], dim=-1)
    out = np.empty((batch.shape[0], m, len(names)))
    for j, name in enumerate(names):
        out[..., j] = _TERMS[name](kin, context, config)[:, -m:]
    return out


def per_step_terms(xy: Array, context: FeatureContext, names: Sequence[str],
                   config: FeatureConfig = FeatureConfig()) -> torch.Tensor:
    """Per-step terms as a torch tensor, (K, N, F) (or (N, F) for one (N, 2) series), whose mean over N is
    the features. The j_lon column is 0 at step 0 and j_lon^2 * N/(N-1) after it (see ``_term_j_lon``)."""
    names = _check(names, context)
    batch, single = _as_batch(xy)
    terms = _terms(batch, context, names, config)
    return terms[0] if single else terms


def compute_features(xy: Array, context: FeatureContext, names: Sequence[str],
                     config: FeatureConfig = FeatureConfig()) -> torch.Tensor:
    """Features (K, F) of a (K, N, 2) batch, or (F,) of one (N, 2) series; torch, differentiable in ``xy``."""
    return per_step_terms(xy, context, names, config).mean(dim=-2)


def feature_array(xy: Array, context: FeatureContext, names: Sequence[str],
                  config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """:func:`compute_features` as a numpy array: numpy positions are computed in numpy (no graph), torch
    ones in torch without a graph."""
    names = _check(names, context)
    if _is_tensor(xy):
        with _torch().no_grad():
            return compute_features(xy, context, names, config).numpy().copy()
    batch, single = _as_batch(xy, "numpy")
    f = _terms(batch, context, names, config).mean(axis=-2)
    return f[0] if single else f


def step_terms(xy: np.ndarray, context: FeatureContext, names: Sequence[str],
               config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """(F,) per-step terms at the last frame of an (n, 2) series (``per_step_terms(xy)[-1]``), in numpy and
    computing only the rows that frame needs (the env's per-step hot path)."""
    names = _check(names, context)
    batch, _ = _as_batch(xy, "numpy")
    return _terms(batch, context, names, config, batch.shape[1] - 1)[0, -1]


def window_step_terms(driven_xy: Sequence[np.ndarray] | np.ndarray, context: FeatureContext, names: Sequence[str],
                      config: FeatureConfig = FeatureConfig(), window: int = FEATURE_WINDOW) -> np.ndarray:
    """(F,) per-step terms at the current (last) frame of a driven history (frames 0..t), from its last
    ``window`` frames (causal: the end-of-window Savitzky-Golay fit). ``context`` is the episode's (the
    other vehicle from frame 0 on); its window is cut here, the ego's arc length to the conflict point
    reduced by what was driven before it."""
    hi = len(driven_xy)
    lo = max(0, hi - window)
    xy = np.asarray(driven_xy[lo:hi], dtype=np.float64)
    if context.other_xy is not None or context.other_s is not None:
        done = np.asarray(driven_xy[: lo + 1], dtype=np.float64)
        context = context.window(lo, hi, float(np.hypot(*np.diff(done, axis=0).T).sum()) if lo else 0.0)
    return step_terms(xy, context, names, config)


# --- normalisation -------------------------------------------------------------------------------

def fit_scales(f_demo: np.ndarray | torch.Tensor, min_scale: float = 1e-12) -> np.ndarray:
    """The normalizers every method divides its features by: each feature's maximum |f| over the training
    demonstrations (paper, III-B), ``f_demo`` of shape (..., F).

    A feature whose maximum is below ``min_scale`` (never active on the training set, e.g. an interaction
    term that is always ~0) keeps scale 1 rather than dividing by ~0.
    """
    f = np.asarray(f_demo.detach().numpy() if _is_tensor(f_demo) else f_demo, dtype=np.float64)
    if f.ndim < 1 or f.size == 0:
        raise ValueError(f"cannot fit scales on an empty feature set (shape {f.shape})")
    f = f.reshape(-1, f.shape[-1])
    if not np.isfinite(f).all():
        bad = np.flatnonzero(~np.isfinite(f).all(axis=1))
        raise ValueError(f"cannot fit scales on non-finite features (rows {bad[:10].tolist()})")
    top = np.abs(f).max(axis=0)
    return np.where(top > min_scale, top, 1.0)
