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
def lerp_rows(tables, rows, pos, step):
    """``tables[c, rows[k], f]`` linearly interpolated at the fractional index f = clip(pos[k] / step, 0, M - 1),
    for C tables (C, P, M) and flat (K,) rows and positions: (C, K)."""
    C, M = tables.shape[0], tables.shape[2]
    out = np.empty((C, pos.shape[0]))
    for k in range(pos.shape[0]):
        f = min(max(pos[k] / step, 0.0), M - 1.0)
        i = min(np.int64(f), M - 2)
        u = f - i
        for c in range(C):
            out[c, k] = tables[c, rows[k], i] * (1 - u) + tables[c, rows[k], i + 1] * u
    return out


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
    back = np.empty((T, B, L), np.int64)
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
