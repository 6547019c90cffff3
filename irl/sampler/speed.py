"""Step III: speed profiles along the smoothed paths, as (K, N) arrays on the 0.1 s grid.

1. Suggested profiles: the time-optimal plan under a speed cap, a lateral-acceleration limit
   (v <= sqrt(a_lat / |kappa|)), the acceleration and braking limits (a backward pass in arc length
   gives the braking envelope, a forward pass in time accelerates up to it), optional stop lines
   (yield: stay short of the conflict zone until a release time) and car following (a safe speed
   behind agents ahead in the path corridor). Families of caps / limits model driver styles.
2. Local samples: C1 piecewise-cubic (Hermite) speed curves in time that start at the initial
   speed and acceleration and pass through perturbed speeds/accelerations of the suggestion at
   knots every ``knot_interval`` seconds.
3. Decisions for interactive demonstrations: yield (outside the conflict zone until the other
   vehicle has left it plus a gap) or pass (out of the zone before it arrives minus a gap).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roundabout_env.kinematics import DT

from irl.sampler.config import InteractionConfig, SpeedConfig
from irl.sampler.filter_kernels import limits_mask
from irl.sampler.kernels import forward_profiles, hermite_eval, trapezoid_distance


def braking_envelope(curvature: np.ndarray, ds: float, v_cap: np.ndarray, a_lat: np.ndarray,
                     a_brake: float) -> np.ndarray:
    """(R, M) highest speed at each arc length from which the driver can brake (at ``a_brake``) to respect
    ``min(v_cap, sqrt(a_lat / |kappa|))`` everywhere ahead; curvature (R, M), v_cap and a_lat (R,)."""
    lim = np.minimum(v_cap[:, None], np.sqrt(a_lat[:, None] / np.maximum(np.abs(curvature), 1e-9)))
    env = lim.copy()
    inc = 2.0 * a_brake * ds
    for m in range(env.shape[1] - 2, -1, -1):   # backward pass: v_m^2 <= v_(m+1)^2 + 2 a ds
        np.minimum(env[:, m], np.sqrt(env[:, m + 1] ** 2 + inc), out=env[:, m])
    return env


@dataclass(frozen=True, eq=False)
class Leaders:
    """Agents ahead along each path: own arc length (P, A, N) of agent a, NaN where not in the corridor."""

    s: np.ndarray
    speed: np.ndarray      # (A, N)
    half_length: np.ndarray  # (A,)


def suggested_profiles(envelope: np.ndarray, ds: float, env_row: np.ndarray, path: np.ndarray,
                       a_acc: np.ndarray, v0: float, n: int, a_dec_max: float,
                       stop_s: np.ndarray, release: np.ndarray, a_stop: np.ndarray,
                       leaders: Leaders | None, ego_half_length: float, cfg: SpeedConfig
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Forward simulation in time of S suggested profiles at once; returns own arc length and speed (S, n).

    Suggestion i follows envelope row ``env_row[i]`` on path ``path[i]``, accelerates at ``a_acc[i]``,
    and stays short of ``stop_s[i]`` (braking at ``a_stop[i]``) before step ``release[i]``.
    """
    if leaders is not None and leaders.s.shape[1]:
        l_s, l_v, l_h = leaders.s, leaders.speed, leaders.half_length
    else:
        l_s, l_v, l_h = np.zeros((1, 0, n)), np.zeros((0, n)), np.zeros(0)
    f = lambda x: np.ascontiguousarray(x, float)
    s, v = forward_profiles(f(envelope), float(ds), np.ascontiguousarray(env_row, np.int64),
                            np.ascontiguousarray(path, np.int64), f(a_acc), float(v0), int(n), float(a_dec_max),
                            f(stop_s), np.ascontiguousarray(release, np.int64), f(a_stop), f(l_s), f(l_v), f(l_h),
                            float(ego_half_length), float(cfg.follow_gap), float(cfg.follow_decel), DT)
    return s, v


def knot_times(n: int, interval: float) -> np.ndarray:
    """Knot times 0, interval, 2 interval, ... and the horizon's end (a short last segment is merged)."""
    end = (n - 1) * DT
    t = np.arange(0.0, end, interval)
    if len(t) > 1 and end - t[-1] < 0.5 * interval:
        t = t[:-1]
    return np.r_[t, end]


def hermite_profiles(knot_t: np.ndarray, knot_v: np.ndarray, knot_a: np.ndarray, n: int, order: str = "F"
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Speeds and accelerations (K, n) of C1 piecewise-cubic curves through knots (K, J) at times (J,).

    ``order`` "F": laid out as the numpy formula's broadcast gave them (time-major), which sums over time
    depend on to the last bit; "C": row-major, for passes along each profile (same values)."""
    t = np.arange(n) * DT
    j = np.clip(np.searchsorted(knot_t, t, side="right") - 1, 0, len(knot_t) - 2)
    T = knot_t[j + 1] - knot_t[j]
    u = (t - knot_t[j]) / T
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
    K = len(knot_v)
    v, acc = (np.empty((n, K)).T if order == "F" else np.empty((K, n)) for _ in range(2))
    hermite_eval(j, h00, h10 * T, h01, h11 * T, d00, d10 * T, d01, d11 * T, T,
                 np.ascontiguousarray(knot_v, float), np.ascontiguousarray(knot_a, float), v, acc)
    return v, acc


def _smoothstep(knot_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """3u^2 - 2u^3 of u = t / T and its time derivative at the knots: 0 -> 1 with zero slope at both ends."""
    u, T = knot_t / knot_t[-1], knot_t[-1]
    return 3 * u**2 - 2 * u**3, 6 * u * (1 - u) / T


def _bump(knot_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """16 u^2 (1 - u)^2 and its time derivative at the knots: zero speed and slope at both ends."""
    u, T = knot_t / knot_t[-1], knot_t[-1]
    return 16 * u**2 * (1 - u) ** 2, 32 * u * (1 - u) * (1 - 2 * u) / T


def _close_distance(knot_t: np.ndarray, knot_v: np.ndarray, knot_a: np.ndarray, n: int, distance: np.ndarray,
                    shape: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Knots plus c * shape, with c (K,) such that each profile travels ``distance`` over the horizon. The
    travelled distance is linear in the knots, so c is solved in closed form for all rows at once (exactly for
    the trapezoidal arc length every sample uses)."""
    dv, da = shape
    v, _ = hermite_profiles(knot_t, knot_v, knot_a, n)
    w, _ = hermite_profiles(knot_t, dv[None], da[None], n)
    travelled = lambda x: 0.5 * DT * (x[:, 1:] + x[:, :-1]).sum(1)
    c = (np.asarray(distance, float) - travelled(v)) / travelled(w)
    return knot_v + c[:, None] * dv, knot_a + c[:, None] * da


def steer_to_goal(knot_t: np.ndarray, knot_v: np.ndarray, knot_a: np.ndarray, n: int, distance: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Knots (K, J) of the profiles that travel ``distance`` (K,) m over the horizon: each profile plus
    c * smoothstep(t / T), the gentlest shape that leaves the initial speed and acceleration as they are."""
    return _close_distance(knot_t, knot_v, knot_a, n, distance, _smoothstep(knot_t))


def steer_to_goal_state(knot_t: np.ndarray, knot_v: np.ndarray, knot_a: np.ndarray, n: int,
                        distance: np.ndarray, end_speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Knots (K, J) of the profiles that travel ``distance`` (K,) m and end at ``end_speed`` (K,) m/s: each
    profile plus c1 * smoothstep(t / T), which moves the final speed by c1, plus c2 * 16 u^2 (1 - u)^2, a bump
    that leaves both ends' speeds and accelerations as they are and moves only the distance. Both conditions
    are linear: c1 is the final-speed gap, then c2 closes the distance gap."""
    dv, da = _smoothstep(knot_t)
    c1 = np.asarray(end_speed, float) - knot_v[:, -1]
    return _close_distance(knot_t, knot_v + c1[:, None] * dv, knot_a + c1[:, None] * da, n, distance,
                           _bump(knot_t))


def local_samples(sugg_v: np.ndarray, v0: float, a0: float, cfg: SpeedConfig, rng: np.random.Generator,
                  goal: np.ndarray | None = None, goal_speed: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``n_local`` Hermite samples around each suggestion (S, n): (own s, speed, acceleration) (S*n_local, n)
    and the suggestion index (S*n_local,) of each. The first sample of each suggestion is unperturbed.

    ``goal`` (S, n_local): the distance each sample travels over the horizon (goal-conditioned sets); it
    replaces the random common shift of the knots by the one that reaches it (:func:`steer_to_goal`).
    ``goal_speed`` (S, n_local), with ``goal``: the final speed each sample also ends at
    (:func:`steer_to_goal_state`; ignored on horizons too short for an interior knot)."""
    S, n = sugg_v.shape
    kt = knot_times(n, cfg.knot_interval)
    ki = np.clip(np.round(kt / DT).astype(int), 0, n - 1)
    sugg_a = np.gradient(sugg_v, DT, axis=1) if n > 1 else np.zeros_like(sugg_v)
    kv = np.repeat(sugg_v[:, ki], cfg.n_local, axis=0)
    ka = np.repeat(sugg_a[:, ki], cfg.n_local, axis=0)
    J = len(kt)
    # independent scales for the knot speeds (mostly a_lon) and accelerations (mostly j_lon): one common
    # scale made the two features move together across a set (within-set correlation 0.86 on synthetic NID),
    # which leaves their weights poorly identified
    scale = rng.choice(np.asarray(cfg.perturbation_scales, float), size=(2, S, cfg.n_local, 1))
    dv = rng.uniform(-cfg.dv_knot, cfg.dv_knot, size=(S, cfg.n_local, J)) * scale[0]
    da = rng.uniform(-cfg.da_knot, cfg.da_knot, size=(S, cfg.n_local, J)) * scale[1]
    shift = rng.uniform(-cfg.dv_shift, cfg.dv_shift, size=(S, cfg.n_local, 1))
    if goal is None:
        dv += shift
    dv[:, 0], da[:, 0] = 0.0, 0.0
    kv = np.maximum(kv + dv.reshape(-1, J), 0.0)
    ka = ka + da.reshape(-1, J)
    ka = np.where(kv < 0.1, 0.0, ka)               # a stop is held, not passed through
    kv[:, 0], ka[:, 0] = v0, a0
    if goal is not None and goal_speed is not None and J > 2:   # the bump needs an interior knot
        kv, ka = steer_to_goal_state(kt, kv, ka, n, np.asarray(goal, float).reshape(-1),
                                     np.asarray(goal_speed, float).reshape(-1))
    elif goal is not None:
        kv, ka = steer_to_goal(kt, kv, ka, n, np.asarray(goal, float).reshape(-1))
    v, a = hermite_profiles(kt, kv, ka, n, order="C")   # the filters run along each profile
    return travelled(v), v, a, np.repeat(np.arange(S), cfg.n_local)


def travelled(v: np.ndarray) -> np.ndarray:
    """Own arc lengths (K, n) of speed profiles (K, n) from 0, by the trapezoidal rule (the layout of ``v``)."""
    s = np.empty_like(v)
    trapezoid_distance(v, DT, s)
    return s


def smoothed_suggestions(sug_s: np.ndarray, sug_v: np.ndarray, sigmas: tuple[float, ...]
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The suggestions (S, n) as planned and Gaussian-smoothed in time for each sigma > 0 (seconds):
    (own s, speed) (S * len(sigmas), n) and the index of the original suggestion of each row."""
    from scipy.ndimage import gaussian_filter1d
    S, n = sug_v.shape
    vs, idx = [], []
    for sigma in sigmas:
        if sigma > 0:
            v = gaussian_filter1d(sug_v, sigma / DT, axis=1, mode="nearest")
            v[:, 0] = sug_v[:, 0]
        else:
            v = sug_v
        vs.append(v)
        idx.append(np.arange(S))
    v = np.concatenate(vs)
    return travelled(v), v, np.concatenate(idx)


def within_limits(s: np.ndarray, v: np.ndarray, a: np.ndarray, ok: np.ndarray, curvature: np.ndarray, ds: float,
                  path: np.ndarray, v_max: float, a_acc: float, a_dec: float, a_lat_max: float,
                  negative_speed_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """(K,) samples among ``ok`` whose speeds, longitudinal and lateral accelerations respect the limits, and
    (K,) their speed dips below ``-negative_speed_tol`` (a sample without one has its speeds clipped to >= 0 first).

    Own arc lengths s, speeds v and accelerations a (K, N) on paths ``path`` (K,) of ``curvature`` (P, M) with
    arc-length step ``ds`` (the lateral acceleration is v^2 kappa). Limits are widened to the initial state's
    values where it already exceeds them."""
    a_acc = max(a_acc, float(a[ok, 0].max(initial=0.0)))
    a_dec = max(a_dec, float(-a[ok, 0].min(initial=0.0)))
    v_max = max(v_max, float(v[ok, 0].max(initial=0.0)))   # the clipping changes no maximum above v_max > 0
    f = lambda x: np.ascontiguousarray(x, float)   # noqa: E731
    return limits_mask(s, v, a, np.ascontiguousarray(ok, np.bool_), f(curvature), np.ascontiguousarray(path, np.int64),
                       float(ds), float(negative_speed_tol), float(v_max), float(a_acc), float(a_dec), float(a_lat_max))


@dataclass(frozen=True)
class Conflict:
    """The conflict zone of an ID pair in time: the other vehicle occupies it on steps [t_in, t_out)."""

    t_in: int            # first step the other vehicle is in the zone
    t_out: int           # first step after it has left the zone (n if it never leaves within the horizon)
    r_ego: float         # m: the ego is in the zone when |s - s_conflict| <= r_ego
    r_other: float


def conflict_window(other_s: np.ndarray, ego_length: float, other_length: float,
                    cfg: InteractionConfig) -> Conflict | None:
    """The other vehicle's occupancy of the conflict zone from its arc length to the conflict point (N,)."""
    r_o = other_length / 2 + cfg.zone_margin
    occ = np.abs(np.nan_to_num(np.asarray(other_s, float), nan=np.inf)) <= r_o
    if not occ.any():
        return None
    idx = np.nonzero(occ)[0]
    return Conflict(int(idx[0]), int(idx[-1]) + 1, ego_length / 2 + cfg.zone_margin, r_o)


def decisions(s: np.ndarray, s_conflict: np.ndarray, conflict: Conflict | None, cfg: InteractionConfig,
              rows: np.ndarray | None = None) -> np.ndarray:
    """(K,) tags of own-arc-length profiles s (K, N) (or of its ``rows`` (K,)) with conflict points s_conflict
    (K,): "free" without a conflict, else "yield", "pass", or "" (neither: the sample is to be rejected)."""
    rows = slice(None) if rows is None else rows
    K, n = len(s_conflict), s.shape[1]
    if conflict is None:
        return np.full(K, "free", dtype="<U5")
    enter, leave = s_conflict - conflict.r_ego, s_conflict + conflict.r_ego
    out = np.full(K, "", dtype="<U5")
    until = min(n, conflict.t_out + int(np.ceil(cfg.yield_gap / DT - 1e-9)) + 1)   # steps that must stay out
    yielded = (s[rows, :until] < enter[:, None]).all(1)
    by = conflict.t_in - int(np.ceil(cfg.pass_gap / DT - 1e-9))                   # step by which it has left
    passed = (s[rows, max(by, 0)] > leave) if by >= 0 else s[rows, 0] > leave
    out[passed] = "pass"
    out[yielded & ~passed] = "yield"
    return out
