"""Compiled (numba) loops for the hot numpy formulas of the data layer and the sampler.

Each kernel performs the same floating-point operations in the same order as the numpy expression it
replaces (no fast-math, no fused multiply-add), so results are bit-identical to it; the tests compare
each against its numpy formula. They exist because the numpy forms build (P, R) or (K, N) temporaries,
or step through time in Python, where a loop over the elements needs none.
"""
from __future__ import annotations

import numpy as np
from numba import njit

_JIT = dict(cache=True, nogil=True, error_model="numpy")


@njit(**_JIT)
def project_polyline(pts, a, ab, L2, s_knots):
    """Frenet (s, d) of points (P, 2) on the polyline with segment starts ``a`` (R, 2), vectors ``ab``,
    squared lengths ``L2`` and start arc lengths ``s_knots`` (R,): the closest point over all segments
    (the first of equal ones), its arc length and the signed distance (left +)."""
    P, R = pts.shape[0], a.shape[0]
    s_out = np.empty(P)
    d_out = np.empty(P)
    for i in range(P):
        px, py = pts[i, 0], pts[i, 1]
        best, jb, ub = np.inf, 0, 0.0
        for j in range(R):
            u = ((px - a[j, 0]) * ab[j, 0] + (py - a[j, 1]) * ab[j, 1]) / L2[j]
            u = min(max(u, 0.0), 1.0)
            dx = px - (a[j, 0] + u * ab[j, 0])
            dy = py - (a[j, 1] + u * ab[j, 1])
            d2 = dx * dx + dy * dy
            if d2 < best:
                best, jb, ub = d2, j, u
        s_out[i] = s_knots[jb] + ub * np.sqrt(L2[jb])
        cross = ab[jb, 0] * (py - a[jb, 1]) - ab[jb, 1] * (px - a[jb, 0])
        d_out[i] = np.sign(cross) * np.sqrt(best)
    return s_out, d_out


@njit(**_JIT)
def lerp_index(pos, step, M):
    """The segment i and weight u of position ``pos`` on a grid of M points ``step`` apart (held at the ends):
    the fractional index f = clip(pos / step, 0, M - 1), i = min(floor f, M - 2), u = f - i."""
    f = min(max(pos / step, 0.0), M - 1.0)
    i = min(np.int64(f), M - 2)
    return i, f - i


@njit(**_JIT)
def lerp_rows(tables, rows, pos, step):
    """``tables[c, rows[k], f]`` linearly interpolated at the fractional index f = clip(pos[k] / step, 0, M - 1),
    for C tables (C, P, M) and flat (K,) rows and positions: (C, K)."""
    C, M = tables.shape[0], tables.shape[2]
    out = np.empty((C, pos.shape[0]))
    for k in range(pos.shape[0]):
        i, u = lerp_index(pos[k], step, M)
        for c in range(C):
            out[c, k] = lerp_at(tables[c], rows[k], i, u)
    return out


@njit(**_JIT)
def lerp_at(table, r, i, u):
    """Row ``r`` of ``table`` (P, M) between points i and i + 1 at weight u (see :func:`lerp_index`)."""
    return table[r, i] * (1 - u) + table[r, i + 1] * u


@njit(**_JIT)
def viterbi_paths(E, lengths, pred, step, cost_jump):
    """The cheapest lanelet per frame of B tracks at once: emission costs ``E`` (T, B, L), track lengths (B,),
    per lanelet its predecessors ``pred`` (L, P) and their step costs ``step`` (L, P, infinite where padded),
    and a jump from the cheapest state at ``cost_jump``. Per step and lanelet: the best predecessor (the first
    of equal ones) if cheaper than staying, then the jump if cheaper still; a finished track keeps its
    costs. Returns (T, B) lanelet indices (past a track's end: its last)."""
    T, B, L = E.shape
    P = pred.shape[1]
    cost = E[0].copy()
    new = np.empty_like(cost)
    back = np.empty((T, B, L), np.int32)   # a lanelet index per state and frame: 4 bytes are plenty
    for b in range(B):
        for l in range(L):
            back[0, b, l] = l
    for t in range(1, T):
        for b in range(B):
            lo, arg = cost[b, 0], 0
            for l in range(1, L):
                if cost[b, l] < lo:
                    lo, arg = cost[b, l], l
            jump = lo + cost_jump
            active = t < lengths[b]
            for l in range(L):
                val, k = cost[b, pred[l, 0]] + step[l, 0], 0
                for p in range(1, P):
                    c = cost[b, pred[l, p]] + step[l, p]
                    if c < val:
                        val, k = c, p
                best, src = cost[b, l], l
                if val < best:
                    best, src = val, pred[l, k]
                if jump < best:
                    best, src = jump, arg
                if active:
                    back[t, b, l] = src
                    new[b, l] = best + E[t, b, l]
                else:
                    back[t, b, l] = l
                    new[b, l] = cost[b, l]
        cost, new = new, cost
    path = np.empty((T, B), np.int64)
    for b in range(B):
        state = 0
        for l in range(1, L):
            if cost[b, l] < cost[b, state]:
                state = l
        for t in range(T - 1, -1, -1):
            path[t, b] = state
            state = back[t, b, state]
    return path


@njit(**_JIT)
def interp_one(x, xp, fp):
    """``np.interp(x, xp, fp)`` of one value, by numpy's own steps: NaN passes through, the ends are held, a
    knot is returned as is, else slope * (x - xp[j]) + fp[j], retried from the right knot when that is NaN."""
    n = xp.shape[0]
    if np.isnan(x):
        return x
    if x < xp[0]:
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    lo, hi = 0, n   # the last j with xp[j] <= x
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    j = lo
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if np.isnan(out):
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if np.isnan(out) and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


@njit(**_JIT)
def interp_many(x, xp, fp):
    """:func:`interp_one` of every value of a flat array (what the tests compare with ``np.interp``)."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        out[i] = interp_one(x[i], xp, fp)
    return out


@njit(**_JIT)
def closest_segments(pts, a, ab, L2, seg_heading, heading, weight):
    """Index of the closest segment (segment starts ``a``, vectors ``ab``, squared lengths ``L2``) to each of
    points (P, 2), the first of equal ones; with headings (P,) (an empty array: none), the distance plus
    ``weight`` times the absolute heading difference wrapped to [0, pi] (highway-env's distance_with_heading)."""
    P, R = pts.shape[0], a.shape[0]
    out = np.empty(P, np.int64)
    use_heading = heading.shape[0] > 0
    for i in range(P):
        px, py = pts[i, 0], pts[i, 1]
        best, jb = np.inf, 0
        for j in range(R):
            u = ((px - a[j, 0]) * ab[j, 0] + (py - a[j, 1]) * ab[j, 1]) / L2[j]
            u = min(max(u, 0.0), 1.0)
            dx = a[j, 0] + u * ab[j, 0] - px
            dy = a[j, 1] + u * ab[j, 1] - py
            d = np.sqrt(dx ** 2 + dy ** 2)
            if use_heading:
                d = d + weight * np.abs((heading[i] - seg_heading[j] + np.pi) % (2 * np.pi) - np.pi)
            if d < best:
                best, jb = d, j
        out[i] = jb
    return out
