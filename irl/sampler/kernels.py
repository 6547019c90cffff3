"""Compiled (numba) time loops of the sampler's speed profiles and path smoothing (see :mod:`roundabout_env.kernels` for the rules:
the same operations in the same order as the numpy formulas, so the samples are bit-identical)."""
from __future__ import annotations

import numpy as np
from numba import njit

from roundabout_env.kernels import interp_one, lerp_at, lerp_index
from roundabout_env.kinematics import DT

_JIT = dict(cache=True, nogil=True, error_model="numpy")


@njit(**_JIT)
def forward_profiles(envelope, ds, env_row, path, a_acc, v0, n, a_dec_max, stop_s, release, a_stop,
                     leader_s, leader_speed, leader_half, ego_half_length, follow_gap, follow_decel, dt):
    """The time loop of :func:`irl.sampler.speed.suggested_profiles` (leader_s (P, A, N); A may be 0)."""
    S, M, A = env_row.shape[0], envelope.shape[1], leader_s.shape[1]
    s = np.zeros((S, n))
    v = np.zeros((S, n))
    for i in range(S):
        si, vi = 0.0, v0
        v[i, 0] = v0
        for t in range(n - 1):
            f = min(max(si / ds, 0.0), M - 1.0)
            j = min(np.int64(f), M - 2)
            u = f - j
            target = envelope[env_row[i], j] * (1 - u) + envelope[env_row[i], j + 1] * u
            if t < release[i]:
                v_stop = np.sqrt(2.0 * a_stop[i] * max(stop_s[i] - si, 0.0))
                target = min(target, v_stop)
            if A:
                v_f = np.inf
                for a in range(A):
                    ls = leader_s[path[i], a, t]
                    if ls > si:
                        gap = ls - si - ego_half_length - leader_half[a] - follow_gap
                        sp = leader_speed[a, t] * leader_speed[a, t] if gap > 0 else 0.0
                        va = np.sqrt(max(2.0 * follow_decel * max(gap, 0.0) + sp, 0.0))
                        v_f = min(v_f, va)
                target = min(target, v_f)
            vn = min(max(target, max(vi - a_dec_max * dt, 0.0)), vi + a_acc[i] * dt)
            si = si + 0.5 * (vi + vn) * dt
            vi = vn
            s[i, t + 1], v[i, t + 1] = si, vi
    return s, v


@njit(**_JIT)
def hermite_eval(j, h00, h10T, h01, h11T, d00, d10T, d01, d11T, T, knot_v, knot_a, v, acc):
    """Speeds and accelerations (K, n) of :func:`irl.sampler.speed.hermite_profiles` from its basis at the
    n times (segment j, basis values with T folded in as the numpy formula groups it), into ``v`` and ``acc``
    (K, n), of either layout (the loops follow it)."""
    K, n = knot_v.shape[0], j.shape[0]
    if v.strides[0] <= v.strides[1]:   # (n, K) in memory, transposed: the layout the numpy broadcast gave
        for t in range(n):
            for k in range(K):
                _hermite_point(j, h00, h10T, h01, h11T, d00, d10T, d01, d11T, T, knot_v, knot_a, v, acc, k, t)
    else:
        for k in range(K):
            for t in range(n):
                _hermite_point(j, h00, h10T, h01, h11T, d00, d10T, d01, d11T, T, knot_v, knot_a, v, acc, k, t)


@njit(**_JIT)
def _hermite_point(j, h00, h10T, h01, h11T, d00, d10T, d01, d11T, T, knot_v, knot_a, v, acc, k, t):
    jt = j[t]
    v0, v1, a0, a1 = knot_v[k, jt], knot_v[k, jt + 1], knot_a[k, jt], knot_a[k, jt + 1]
    v[k, t] = h00[t] * v0 + h10T[t] * a0 + h01[t] * v1 + h11T[t] * a1
    acc[k, t] = (d00[t] * v0 + d10T[t] * a0 + d01[t] * v1 + d11T[t] * a1) / T[t]


@njit(**_JIT)
def _force(nodes, k, a, b, c, scale, w):
    """``w`` times the normalised contraction |2 p_b - p_a - p_c| / scale of node b at station k+1 between node a
    at station k and node c at station k+2 (nodes (Kn, G, 2)): the elastic band's term, see :mod:`.paths`."""
    mx, my = 2 * nodes[k + 1, b, 0] - nodes[k, a, 0], 2 * nodes[k + 1, b, 1] - nodes[k, a, 1]
    lx, ly = mx - nodes[k + 2, c, 0], my - nodes[k + 2, c, 1]
    return w * (np.sqrt(lx * lx + ly * ly) / scale)


@njit(**_JIT)
def viable_pairs(nodes, scale, w, pair_ok, f_unary, thr):
    """The backward programme of :func:`irl.sampler.paths.sample_paths`: viable[k, a, b] (Kn-1, G, G), the pair
    (a at station k, b at k+1) is usable (``pair_ok``) and continues to the last station through nodes whose
    force (contraction + ``f_unary`` (Kn, G)) stays <= ``thr``. Forces are computed where asked, not stored."""
    n, G = pair_ok.shape[0] + 1, pair_ok.shape[1]
    viable = np.zeros(pair_ok.shape, np.bool_)
    for a in range(G):
        for b in range(G):
            viable[n - 2, a, b] = pair_ok[n - 2, a, b] and f_unary[n - 1, b] <= thr
    for k in range(n - 3, -1, -1):
        for a in range(G):
            for b in range(G):
                if pair_ok[k, a, b]:
                    for c in range(G):
                        if viable[k + 1, b, c] and _force(nodes, k, a, b, c, scale, w) + f_unary[k + 1, b] <= thr:
                            viable[k, a, b] = True
                            break
    return viable


@njit(**_JIT)
def walk(viable, nodes, scale, w, f_unary, g, thr, i0, target):
    """Node indices (Kn,) of a path from node ``i0`` through viable pairs, each step to the successor (force
    <= ``thr``) whose offset ``g`` is closest to ``target`` (Kn,) (the first of equal ones)."""
    n, G = viable.shape[0] + 1, g.shape[0]
    idx = np.empty(n, np.int64)
    idx[0] = i0
    for k in range(n - 1):
        best, gap = -1, np.inf
        for c in range(G):
            if viable[k, idx[k], c] and (k == 0 or _force(nodes, k - 1, idx[k - 1], idx[k], c, scale, w)
                                         + f_unary[k, idx[k]] <= thr):
                dc = abs(g[c] - target[k + 1])
                if dc < gap or best < 0:
                    best, gap = c, dc
        if best < 0:
            raise ValueError("no viable successor")
        idx[k + 1] = best
    return idx


@njit(**_JIT)
def pursuit_targets(ref_s, ref_x, ref_y, ref_h, look, d, s_k0, dk, x, y, s_est, dx, dy):
    """The first half of one step of :func:`irl.sampler.smoothing.smooth_paths` for P paths: the Newton step
    of the projection (``s_est`` (P,) updated in place) and the offsets (dx, dy) (P,) from (x, y) to each
    path's look-ahead target. The angle to it is ``np.arctan2(dy, dx)``, taken in numpy: numba's arctan2 is
    not numpy's to the last bit, its sin, cos and hypot are."""
    length, nk = ref_s[ref_s.shape[0] - 1], d.shape[1]
    for p in range(x.shape[0]):
        s = min(max(s_est[p], 0.0), length)
        h = interp_one(s, ref_s, ref_h)
        se = s_est[p] + (x[p] - interp_one(s, ref_s, ref_x)) * np.cos(h) + (y[p] - interp_one(s, ref_s, ref_y)) * np.sin(h)
        s_est[p] = se
        st = se + interp_one(se, ref_s, look)
        f = min(max((st - s_k0) / dk, 0.0), nk - 1.0)
        i = min(np.int64(f), nk - 2)
        u = f - i
        off = d[p, i] * (1 - u) + d[p, i + 1] * u
        sc = min(max(st, 0.0), length)
        ht = interp_one(sc, ref_s, ref_h)
        dx[p] = (interp_one(sc, ref_s, ref_x) + -np.sin(ht) * off) - x[p]
        dy[p] = (interp_one(sc, ref_s, ref_y) + np.cos(ht) * off) - y[p]


@njit(**_JIT)
def pursuit_advance(to_target, dx, dy, x, y, yaw, s_est, kmax, step, m, xy, heading, curvature, s_ref):
    """The second half of the step: the pure-pursuit curvature from the direction ``to_target`` (P,) and
    distance of the target, row ``m`` of the outputs (P, M[, 2]) written, and the pose (x, y, yaw) (P,)
    moved ``step`` metres along the arc (in place)."""
    for p in range(x.shape[0]):
        ang = (to_target[p] - yaw[p] + np.pi) % (2 * np.pi) - np.pi   # numba's float % is numpy's
        ld = max(np.hypot(dx[p], dy[p]), 1e-3)
        k = min(max(2 * np.sin(ang) / ld, -kmax), kmax)
        xy[p, m, 0], xy[p, m, 1], heading[p, m], curvature[p, m], s_ref[p, m] = x[p], y[p], yaw[p], k, s_est[p]
        mid = yaw[p] + 0.5 * k * step
        x[p] = x[p] + step * np.cos(mid)
        y[p] = y[p] + step * np.sin(mid)
        yaw[p] = yaw[p] + k * step


@njit(**_JIT)
def trapezoid_distance(v, dt, s):
    """``s[:, 0] = 0``, ``s[:, 1:] = np.cumsum(0.5 * (v[:, 1:] + v[:, :-1]) * dt, axis=1)`` into ``s`` (K, n) (any
    layout; cumsum adds in sequence, as this does)."""
    K, n = v.shape
    for k in range(K):
        s[k, 0] = 0.0
        if n > 1:
            acc = 0.5 * (v[k, 1] + v[k, 0]) * dt
            s[k, 1] = acc
            for t in range(2, n):
                acc = acc + 0.5 * (v[k, t] + v[k, t - 1]) * dt
                s[k, t] = acc


@njit(**_JIT)
def pose_rows(xy, heading, rows, pos, step):
    """Positions (K, 2) and headings (K,) of paths ``xy`` (P, M, 2), ``heading`` (P, M) on rows ``rows`` (K,) at
    own arc lengths ``pos`` (K,): :func:`roundabout_env.kernels.lerp_rows` of their three tables."""
    K, M = pos.shape[0], xy.shape[1]
    x_tab, y_tab = xy[:, :, 0], xy[:, :, 1]
    out_xy, out_h = np.empty((K, 2)), np.empty(K)
    for k in range(K):
        i, u = lerp_index(pos[k], step, M)
        out_xy[k, 0] = lerp_at(x_tab, rows[k], i, u)
        out_xy[k, 1] = lerp_at(y_tab, rows[k], i, u)
        out_h[k] = lerp_at(heading, rows[k], i, u)
    return out_xy, out_h

@njit(**_JIT)
def relax_line(px, py, nx, ny, lo, hi, d0, iterations, d):
    """The loop of :func:`irl.sampler.paths.racing_line` on offsets ``d`` (Kn,) in place: points p + n d, their
    discrete Laplacian (0 at the ends) projected on the normals n, the offsets moved by it and clipped to
    [lo, hi] as np.clip does, the first held at ``d0``."""
    n = d.shape[0]
    qx, qy = np.empty(n), np.empty(n)
    for _ in range(iterations):
        for i in range(n):
            qx[i] = px[i] + nx[i] * d[i]
            qy[i] = py[i] + ny[i] * d[i]
        for i in range(n):
            lx, ly = 0.0, 0.0
            if 0 < i < n - 1:
                lx = 0.5 * (qx[i - 1] + qx[i + 1]) - qx[i]
                ly = 0.5 * (qy[i - 1] + qy[i + 1]) - qy[i]
            x = d[i] + (lx * nx[i] + ly * ny[i])
            m = x if (x != x or x > lo[i]) else lo[i]          # np.clip: max then min, NaN kept
            d[i] = m if (m != m or m < hi[i]) else hi[i]
        d[0] = d0


_warm = False


def warm() -> None:
    """Load every kernel (from numba's on-disk cache, compiling it the first time) in this process, with the
    argument types the sampler passes: forked workers then inherit them instead of each loading them again
    (about a second of CPU per worker process and pool)."""
    global _warm
    if _warm:
        return
    from irl.sampler.filter_kernels import clear_of_disks, disks_touch, first_of_equal_rows, limits_mask, near_pairs
    from roundabout_env.kernels import lerp_rows, project_polyline
    f, i = np.ones(2), np.zeros(2, np.int64)
    project_polyline(np.zeros((1, 2)), np.zeros((1, 2)), np.ones((1, 2)), np.ones(1), np.zeros(2))
    lerp_rows(np.zeros((1, 1, 3)), np.zeros(1, np.int64), np.zeros(1), 1.0)
    forward_profiles(np.ones((1, 3)), 1.0, i[:1].copy(), i[:1].copy(), f[:1].copy(), 1.0, 2, 1.0, f[:1].copy(),
                     i[:1].copy(), f[:1].copy(), np.zeros((1, 0, 2)), np.zeros((0, 2)), np.zeros(0), 1.0, 1.0, 1.0, DT)
    for out in (np.empty((3, 2)).T, np.empty((1, 2))):   # (2, 1).T would be typed C-contiguous: (3, 2).T is F
        hermite_eval(i, f, f, f, f, f, f, f, f, f, np.ones((1, 2)), np.ones((1, 2)), out, out.copy(order="A"))
    nodes, pair_ok = np.zeros((3, 2, 2)), np.ones((2, 2, 2), np.bool_)
    walk(viable_pairs(nodes, 1.0, 1.0, pair_ok, np.zeros((3, 2)), 1.0), nodes, 1.0, 1.0, np.zeros((3, 2)), f, 1.0, 0, f)
    z, o = np.zeros(1), np.zeros((1, 1))
    pursuit_targets(f, f, f, f, f, np.zeros((1, 2)), 0.0, 1.0, z.copy(), z.copy(), z.copy(), z.copy(), z.copy())
    pursuit_advance(z, z, z, z.copy(), z.copy(), z.copy(), z, 1.0, 0.1, 0, np.zeros((1, 1, 2)), o.copy(), o.copy(), o.copy())
    v = np.ones((2, 3))
    for layout in (v, np.asfortranarray(v)):   # local samples come transposed (see hermite_eval), suggestions not
        trapezoid_distance(layout, DT, np.empty_like(layout))
    b, ii = np.ones(2, np.bool_), np.zeros(2, np.int64)
    limits_mask(v, v, v, b, v, ii, 1.0, 0.1, 1.0, 1.0, 1.0, 1.0)
    first_of_equal_rows(ii, v, v.view(np.uint64))
    pose_rows(np.ones((1, 3, 2)), np.ones((1, 3)), ii, f, 1.0)
    near_pairs(np.ones((2, 3, 2)), ii, np.ones((2, 2)), f)
    clear_of_disks(np.ones((2, 2)), np.ones((2, 2)), f)
    disks_touch(np.ones((2, 2)), f, f, f, np.ones((2, 2, 2)), ii, f)
    relax_line(f, f, f, f, f, f, 0.0, 1, f.copy())
    _warm = True
