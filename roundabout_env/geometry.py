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
