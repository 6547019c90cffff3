"""What the recorded traffic is to the sampler: the agents near the sampled corridor (and their Frenet
coordinates), the static ones that block paths, which smoothed paths touch them or leave the road, and the
agents driving ahead in each path's corridor (for car following)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from roundabout_env.episode import Agents, obstacles
from roundabout_env.kinematics import DT

from irl.sampler.collision import disk_cover
from irl.sampler.config import SamplerConfig
from irl.sampler.speed import Leaders


def near_agents(demo, ref, s0: float, reach: float, cfg: SamplerConfig):
    """All recorded agents (and the ID's other vehicle if it is not among them), restricted to the frames
    where they are near the sampled corridor (the cheap prefilter of the collision check), with their
    Frenet coordinates (A, N) on the reference."""
    obs = obstacles(demo)
    if len(obs) == 0:
        return obs, np.zeros((0, demo.n)), np.zeros((0, demo.n))
    s_a = np.full(obs.valid.shape, np.nan)
    d_a = np.full(obs.valid.shape, np.nan)
    s_a[obs.valid], d_a[obs.valid] = ref.project(obs.xy[obs.valid])
    left, right = ref.width_at(s_a)
    near = (obs.valid & (s_a > s0 - 15.0) & (s_a < s0 + reach + 15.0)
            & (d_a < left + cfg.collision.corridor) & (d_a > -right - cfg.collision.corridor))
    # an agent the recorded ego already overlaps at the first frame (recording noise) cannot be avoided
    from irl.sampler.collision import rectangles_overlap
    init = demo.initial_state
    at0 = obs.valid[:, 0] & rectangles_overlap(np.broadcast_to(init["xy"], (len(obs), 2)), np.full(len(obs), init["heading"]),
                                               demo.length, demo.width, obs.xy[:, 0], obs.heading[:, 0],
                                               obs.length, obs.width)
    keep = near.any(1) & ~at0
    o = obs.subset(keep)
    return replace(o, valid=near[keep]), s_a[keep], d_a[keep]


def path_obstacles(obs: Agents, d_a: np.ndarray, cfg: SamplerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Disk centres and radii of the path-level obstacles: static agents off the centre line, and moving
    agents' swept volume over the prediction horizon ``sweep_horizon``."""
    cx, cr = [], []
    n_sweep = int(round(cfg.paths.sweep_horizon / DT))
    for a in range(len(obs)):
        frames = np.nonzero(obs.valid[a])[0]
        if len(frames) == 0:
            continue
        pts = obs.xy[a, frames]
        static = (np.hypot(*(pts - pts[0]).T).max() < cfg.paths.static_displacement
                  and np.abs(d_a[a, frames]).min() >= cfg.paths.static_min_offset)
        use = frames[:1] if static else frames[frames <= n_sweep] if n_sweep > 0 else frames[:0]
        off, r = disk_cover(obs.length[a], obs.width[a], cfg.collision.n_disks)
        for t in use:
            h = obs.heading[a, t]
            cx.append(obs.xy[a, t] + off[:, None] * np.array([np.cos(h), np.sin(h)]))
            cr.append(np.full(len(off), r + cfg.collision.margin))
    if not cx:
        return np.zeros((0, 2)), np.zeros(0)
    return np.concatenate(cx), np.concatenate(cr)


def touches_obstacles(smooth, centres: np.ndarray, radii: np.ndarray, e_off: np.ndarray, e_r: float) -> np.ndarray:
    """(P,) smoothed paths on which the ego's disk cover overlaps a static obstacle disk."""
    P = len(smooth.xy)
    if len(centres) == 0:
        return np.zeros(P, bool)
    u = np.stack([np.cos(smooth.heading), np.sin(smooth.heading)], -1)          # (P, M, 2)
    disks = smooth.xy[:, :, None] + e_off[:, None] * u[:, :, None]              # (P, M, n, 2)
    d2 = ((disks[..., None, :] - centres) ** 2).sum(-1)                           # (P, M, n, O)
    return (d2 < (e_r + radii) ** 2).any((1, 2, 3))


def on_road(smooth, ref, ego_width: float, tol: float = 0.25) -> np.ndarray:
    """(P,) smoothed paths whose centre stays inside the road room (all kept if none does)."""
    p_ref, h_ref = ref.point(smooth.s_ref)
    d = (smooth.xy[..., 1] - p_ref[..., 1]) * np.cos(h_ref) - (smooth.xy[..., 0] - p_ref[..., 0]) * np.sin(h_ref)
    left, right = ref.width_at(smooth.s_ref)
    inside = ((d <= left - ego_width / 2 + tol) & (-d <= right - ego_width / 2 + tol))
    inside[:, :4] = True   # the start is the recorded state, wherever it is
    ok = inside.all(1)
    return ok


def leaders_ahead(obs: Agents, s_a, d_a, smooth, pset, ref, demo) -> Leaders | None:
    """Agents driving ahead in each path's corridor, as own arc lengths (P, A, N) (NaN elsewhere)."""
    if len(obs) == 0:
        return None
    s_a, d_a = np.nan_to_num(s_a, nan=-1e9), np.nan_to_num(d_a, nan=1e9)
    h_ref = np.interp(s_a, ref.s, ref.heading)
    aligned = np.cos(obs.heading - h_ref) > 0.5                        # same direction (within 60 deg)
    d_path = pset.offset_at(s_a)                                       # (P, A, N)
    half = (demo.width + obs.width[None, :, None]) / 2 + 0.3
    inside = obs.valid[None] & aligned[None] & (np.abs(d_a[None] - d_path) < half)
    grid = smooth.ds * np.arange(smooth.xy.shape[1])
    own = np.stack([np.interp(s_a, np.maximum.accumulate(r), grid, right=np.inf) for r in smooth.s_ref])
    own = np.where(inside & np.isfinite(own), own, np.nan)
    # speeds from the agents' positions (the recorded-speed array does not include the ID's other vehicle)
    vel = np.gradient(obs.xy, DT, axis=1) if obs.xy.shape[1] > 1 else np.zeros_like(obs.xy)
    speed = np.where(obs.valid, np.hypot(vel[..., 0], vel[..., 1]), 0.0)
    return Leaders(own, speed, obs.length / 2)
