"""Compiled (numba) filters of the sampler, one pass per sample instead of (K, N) temporaries: the limits and
duplicates of the last step, the collision check's candidate pairs and disk test, the elastic band's edge test.
Like :mod:`.kernels`, each does the numpy formula's operations in its order: the same bits and flags."""
from __future__ import annotations

import numpy as np
from numba import njit

from roundabout_env.kernels import lerp_at, lerp_index

_JIT = dict(cache=True, nogil=True, error_model="numpy")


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
    ``reach[e]`` of ``a_xy[e]``: ``np.nonzero(((ego_xy[:, t_idx] - a_xy) ** 2).sum(-1) < reach ** 2)``.
    Counted first, then written: growing the output inside the loop made every test ten times slower."""
    K, E = ego_xy.shape[0], t_idx.shape[0]
    ax, ay, r2 = a_xy[:, 0].copy(), a_xy[:, 1].copy(), reach * reach
    m = 0
    for k in range(K):
        m += _near_row(ego_xy[k], t_idx, ax, ay, r2, np.empty(0, np.int64), 0)
    kk, ee = np.empty(m, np.int64), np.empty(m, np.int64)
    m = 0
    for k in range(K):
        got = _near_row(ego_xy[k], t_idx, ax, ay, r2, ee, m)
        kk[m:m + got] = k
        m += got
    return kk, ee


@njit(**_JIT)
def _near_row(row, t_idx, ax, ay, r2, out, at):
    """How many agent frames ``e`` are within reach of positions ``row`` (N, 2); written to ``out[at:]`` unless
    ``out`` is empty."""
    m = 0
    write = out.shape[0] > 0
    for e in range(t_idx.shape[0]):
        t = t_idx[e]
        dx = row[t, 0] - ax[e]
        dy = row[t, 1] - ay[e]
        if dx * dx + dy * dy < r2[e]:
            if write:
                out[at + m] = e
            m += 1
    return m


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
