"""Collision checks with disk covers of vehicle rectangles, batched over samples, agents and time.

A rectangle (length L, width W) is covered by n disks centred on its long axis: each disk
circumscribes an L/n x W slice, so the cover contains the rectangle and a disk-disk test is
conservative (it never misses a collision). Pairs the disks flag are then tested exactly with
separating axes, so that close but clear manoeuvres (queues, merges) are not rejected.
"""
from __future__ import annotations

import numpy as np

from roundabout_env.episode import Agents  # obstacles: roundabout_env.episode.obstacles(episode)
from roundabout_env.geometry import rectangles_overlap

from irl.sampler.filter_kernels import disks_touch, near_pairs


def disk_cover(length: float, width: float, n: int) -> tuple[np.ndarray, float]:
    """Offsets (n,) of the disk centres along the heading from the rectangle centre, and their radius."""
    if n < 1:
        raise ValueError(f"need at least one disk per vehicle, got n_disks={n}")
    seg = length / n
    offsets = (np.arange(n) + 0.5) * seg - length / 2
    return offsets, float(np.hypot(seg / 2, width / 2))


def collides(ego_xy: np.ndarray, ego_heading: np.ndarray, ego_length: float, ego_width: float,
             obstacles: Agents, n_disks: int = 3, margin: float = 0.0) -> np.ndarray:
    """(K,) True where trajectory k overlaps an obstacle at some frame.

    ego_xy (K, N, 2), ego_heading (K, N). Only (agent, frame) pairs that are valid are tested; a
    centre-distance prefilter skips pairs farther apart than the two covers can reach.
    """
    K, N = ego_xy.shape[:2]
    hit = np.zeros(K, bool)
    if len(obstacles) == 0 or K == 0:
        return hit
    e_off, e_r = disk_cover(ego_length, ego_width, n_disks)
    a_idx, t_idx = np.nonzero(obstacles.valid)
    # cheap corridor prefilter: drop (agent, frame) pairs outside the box spanned by all samples at that frame
    reach_max = np.hypot(ego_length / 2, ego_width / 2) + np.hypot(obstacles.length / 2, obstacles.width / 2) + margin
    box_lo, box_hi = ego_xy.min(0), ego_xy.max(0)                 # (N, 2)
    p = obstacles.xy[a_idx, t_idx]
    r = reach_max[a_idx, None]
    near = ((p >= box_lo[t_idx] - r) & (p <= box_hi[t_idx] + r)).all(1)
    a_idx, t_idx = a_idx[near], t_idx[near]
    if len(a_idx) == 0:
        return hit
    a_xy = obstacles.xy[a_idx, t_idx]                               # (E, 2)
    a_h = obstacles.heading[a_idx, t_idx]
    a_len, a_wid = obstacles.length[a_idx], obstacles.width[a_idx]
    a_seg = a_len / n_disks
    a_r = np.hypot(a_seg / 2, a_wid / 2)                            # (E,)
    a_off = (np.arange(n_disks)[None] + 0.5) * a_seg[:, None] - a_len[:, None] / 2   # (E, n)
    a_disks = a_xy[:, None] + a_off[..., None] * np.stack([np.cos(a_h), np.sin(a_h)], -1)[:, None]  # (E, n, 2)
    reach = np.hypot(ego_length / 2, ego_width / 2) + np.hypot(a_len / 2, a_wid / 2) + margin  # (E,)
    # candidate pairs by centre distance, compiled: no (K, E) distance array (and no (K, E, 2) gather)
    kk, ee = near_pairs(np.ascontiguousarray(ego_xy, float), np.ascontiguousarray(t_idx, np.int64),
                        np.ascontiguousarray(a_xy, float), np.ascontiguousarray(reach, float))
    if len(kk) == 0:
        return hit
    exy = ego_xy[kk, t_idx[ee]]                                     # (pairs, 2)
    h = ego_heading[kk, t_idx[ee]]
    c = lambda x: np.ascontiguousarray(x, float)   # noqa: E731
    bad = disks_touch(c(exy), c(np.cos(h)), c(np.sin(h)), c(e_off), c(a_disks), np.ascontiguousarray(ee, np.int64),
                      c((e_r + a_r[ee] + margin) ** 2))
    kk, ee, h = kk[bad], ee[bad], h[bad]
    if len(kk) == 0:
        return hit
    # exact test of the disk-positive pairs: separating axes of the two oriented rectangles
    over = rectangles_overlap(exy[bad], h, ego_length + 2 * margin, ego_width + 2 * margin,
                              a_xy[ee], a_h[ee], a_len[ee], a_wid[ee])
    hit[np.unique(kk[over])] = True
    return hit
