"""Small vectorised geometry on polylines."""
from __future__ import annotations

import numpy as np


def project_to_polyline(points: np.ndarray, line: np.ndarray):
    """Closest points on an (n, 2) polyline for (P, 2) points.

    Returns (distance (P,), arc length along the line (P,), segment index (P,), signed offset (P,), left +).
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    a, b = line[:-1], line[1:]
    ab = b - a
    seg_len2 = np.maximum((ab ** 2).sum(1), 1e-12)
    u = np.clip(((pts[:, None, :] - a) * ab).sum(-1) / seg_len2, 0.0, 1.0)   # (P, n-1)
    q = a + u[..., None] * ab
    d2 = ((pts[:, None, :] - q) ** 2).sum(-1)
    j = d2.argmin(1)
    rows = np.arange(len(pts))
    seg_s = np.r_[0.0, np.cumsum(np.sqrt(seg_len2))]
    s = seg_s[j] + u[rows, j] * np.sqrt(seg_len2[j])
    cross = ab[j, 0] * (pts[:, 1] - a[j, 1]) - ab[j, 1] * (pts[:, 0] - a[j, 0])
    dist = np.sqrt(d2[rows, j])
    return dist, s, j, np.sign(cross) * dist


def distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    return project_to_polyline(points, line)[0]


def rectangles_overlap(c1, h1, l1, w1, c2, h2, l2, w2) -> np.ndarray:
    """(P,) whether oriented rectangles overlap (separating axes). Centres (P, 2) or (2,), headings (P,) or
    scalar, lengths and widths (P,) or scalar: one rectangle against many broadcasts."""
    d = np.asarray(c2, float).reshape(-1, 2) - np.asarray(c1, float)
    n = len(d)
    h1, h2 = np.broadcast_to(np.asarray(h1, float), (n,)), np.broadcast_to(np.asarray(h2, float), (n,))
    # the four candidate axes as angles (P, 4); projections of a rectangle onto an axis at angle a:
    # half-length |cos(a - h)| + half-width |sin(a - h)|
    ax = np.stack([h1, h1 + np.pi / 2, h2, h2 + np.pi / 2], 1)
    dist = np.abs(d[:, :1] * np.cos(ax) + d[:, 1:] * np.sin(ax))
    a1, a2 = ax - h1[:, None], ax - h2[:, None]
    r1 = np.asarray(l1, float)[..., None] / 2 * np.abs(np.cos(a1)) + np.asarray(w1, float)[..., None] / 2 * np.abs(np.sin(a1))
    r2 = np.asarray(l2, float)[..., None] / 2 * np.abs(np.cos(a2)) + np.asarray(w2, float)[..., None] / 2 * np.abs(np.sin(a2))
    return (dist <= r1 + r2).all(1)
