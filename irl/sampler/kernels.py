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
def limits_mask(s, v, a, ok, curvature, path, ds, neg_tol, v_max, a_acc, a_dec, a_lat_max):
    """:func:`irl.sampler.speed.within_limits` for the rows ``ok`` (K,) of (K, n) profiles: their speeds with dips
    above ``-neg_tol`` clipped to 0, and lateral accelerations v^2 kappa with kappa interpolated on path
    ``path[k]`` of ``curvature`` (P, M) at own arc lengths ``s`` (as :meth:`SmoothPaths.curvature_at`), without
    building any (K, n) array. Limits already widened to the initial states. Returns (within, dips) (K,)."""
    K, n = v.shape
    M = curvature.shape[1]
    within = np.zeros(K, np.bool_)
    dips = np.zeros(K, np.bool_)
    v_hi, a_hi, a_lo = v_max + 1e-9, a_acc + 1e-9, -a_dec - 1e-9
    for k in range(K):
        if not ok[k]:
            continue
        dip = False
        for t in range(n):
            if not v[k, t] >= -neg_tol:
                dip = True
                break
        dips[k] = dip
        lat_hi = 0.0
        good = True
        for t in range(n):
            vt = v[k, t]
            if not dip and not vt > 0.0:   # np.maximum(v, 0.0) (a zero's sign changes no test below)
                vt = 0.0
            i, u = lerp_index(s[k, t], ds, M)
            lat = vt * vt * lerp_at(curvature, path[k], i, u)
            if t == 0:   # np.maximum(a_lat_max, |a_lat[:, 0]|) + 1e-9 (NaN: the row fails)
                lat_hi = (a_lat_max if a_lat_max >= abs(lat) else abs(lat)) + 1e-9
                if lat != lat:
                    good = False
            if not (vt >= -0.0 and vt <= v_hi and a[k, t] <= a_hi and a[k, t] >= a_lo and abs(lat) <= lat_hi):
                good = False
            if not good:
                break
        within[k] = good
    return within, dips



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
def first_of_equal_rows(path, rows, bits):
    """(K,) True at the first (lowest index) of each group of equal rows (path[k], rows[k]) (float ==): the
    indices ``np.unique(np.c_[path, rows], axis=0, return_index=True)`` gives. ``bits``: ``(rows + 0.0)`` viewed
    as uint64, the hash keys (-0.0 and 0.0 hash alike)."""
    K, C = rows.shape
    h = np.empty(K, np.uint64)
    for k in range(K):
        x = np.uint64(14695981039346656037) ^ np.uint64(path[k])
        for c in range(C):
            x = (x ^ bits[k, c]) * np.uint64(1099511628211)
        h[k] = x
    order = np.argsort(h, kind="mergesort")   # stable: a group lists its rows by index
    first = np.ones(K, np.bool_)
    i = 0
    while i < K:
        j = i + 1
        while j < K and h[order[j]] == h[order[i]]:
            j += 1
        for g in range(i + 1, j):
            b = order[g]
            for f in range(i, g):
                q = order[f]
                if first[q] and path[q] == path[b]:
                    same = True
                    for c in range(C):
                        if not rows[q, c] == rows[b, c]:
                            same = False
                            break
                    if same:
                        first[b] = False
                        break
        i = j
    return first


@njit(**_JIT)
def near_pairs(ego_xy, t_idx, a_xy, reach):
    """(k, e) index pairs, in row-major order, of ego positions ``ego_xy[k, t_idx[e]]`` (K, N, 2) within
    ``reach[e]`` of ``a_xy[e]``: ``np.nonzero(((ego_xy[:, t_idx] - a_xy) ** 2).sum(-1) < reach ** 2)``."""
    K, E = ego_xy.shape[0], t_idx.shape[0]
    cap = 1024
    kk = np.empty(cap, np.int64)
    ee = np.empty(cap, np.int64)
    m = 0
    for k in range(K):
        for e in range(E):
            dx = ego_xy[k, t_idx[e], 0] - a_xy[e, 0]
            dy = ego_xy[k, t_idx[e], 1] - a_xy[e, 1]
            if dx * dx + dy * dy < reach[e] * reach[e]:
                if m == cap:
                    cap *= 2
                    kk2, ee2 = np.empty(cap, np.int64), np.empty(cap, np.int64)
                    kk2[:m], ee2[:m] = kk[:m], ee[:m]
                    kk, ee = kk2, ee2
                kk[m], ee[m] = k, e
                m += 1
    return kk[:m], ee[:m]



@njit(**_JIT)
def disks_touch(exy, cos_h, sin_h, e_off, a_disks, ee, lim):
    """(Q,) pairs whose disk covers touch: the ego's disks at ``exy`` (Q, 2) + ``e_off`` (n,) along (cos_h, sin_h)
    (Q,) against agent-frame ``ee`` (Q,)'s disks ``a_disks`` (E, n', 2), squared centre distance < ``lim`` (Q,):
    the disk test of :func:`irl.sampler.collision.collides` without its (Q, n, n', 2) arrays."""
    Q, n_e, n_a = exy.shape[0], e_off.shape[0], a_disks.shape[1]
    out = np.zeros(Q, np.bool_)
    for q in range(Q):
        e = ee[q]
        for i in range(n_e):
            ex = exy[q, 0] + e_off[i] * cos_h[q]
            ey = exy[q, 1] + e_off[i] * sin_h[q]
            for j in range(n_a):
                dx, dy = ex - a_disks[e, j, 0], ey - a_disks[e, j, 1]
                if dx * dx + dy * dy < lim[q]:
                    out[q] = True
                    break
            if out[q]:
                break
    return out

@njit(**_JIT)
def clear_of_disks(pts, centres, radii):
    """(Q,) points (Q, 2) farther than ``radii`` (O,) from every disk centre (O, 2): the ``> 0`` test of
    :func:`irl.sampler.paths._clearance` (np.sqrt of the summed squares minus the radius)."""
    Q, O = pts.shape[0], centres.shape[0]
    out = np.ones(Q, np.bool_)
    for q in range(Q):
        for o in range(O):
            dx, dy = pts[q, 0] - centres[o, 0], pts[q, 1] - centres[o, 1]
            if not np.sqrt(dx * dx + dy * dy) - radii[o] > 0:
                out[q] = False
                break
    return out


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
    from roundabout_env.kernels import lerp_rows, project_polyline
    f, i = np.ones(2), np.zeros(2, np.int64)
    project_polyline(np.zeros((1, 2)), np.zeros((1, 2)), np.ones((1, 2)), np.ones(1), np.zeros(2))
    lerp_rows(np.zeros((1, 1, 3)), np.zeros(1, np.int64), np.zeros(1), 1.0)
    forward_profiles(np.ones((1, 3)), 1.0, i[:1].copy(), i[:1].copy(), f[:1].copy(), 1.0, 2, 1.0, f[:1].copy(),
                     i[:1].copy(), f[:1].copy(), np.zeros((1, 0, 2)), np.zeros((0, 2)), np.zeros(0), 1.0, 1.0, 1.0, DT)
    for out in (np.empty((2, 1)).T, np.empty((1, 2))):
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
