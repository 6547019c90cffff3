"""Step I: collision-free paths by a discrete elastic band (DEB) over stations along the reference path.

Stations ("knots") every ``knot_spacing`` metres carry lateral nodes ``lateral_step`` apart inside
the road room. A node's force is the weighted sum of

* contraction ``|2 p_i - p_(i-1) - p_(i+1)| / contract_scale`` of the node positions in the plane
  (the elastic band pulls towards straight lines, which cut the ring's curves; measured on the
  Frenet offsets instead it would favour paths that copy the reference's bends); it depends on
  both neighbours, so the search runs over pairs of consecutive nodes,
* repulsion ``repel_distance / clearance`` from obstacle disks (infinite when touching),
* attraction ``|d_i| / room`` towards the lane centre (1 at the road bound),

and only nodes with force <= F_threshold are used. IN/OUT edges are collision-checked against the
obstacles. A backward dynamic programme marks which (previous, current) node pairs can still reach
the last station; walks over the marked pairs steered towards target offsets (constant ones and
randomly redrawn ones) give a diverse set of paths.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roundabout_env.reference import ReferencePath

from irl.sampler.config import PathConfig
from irl.sampler.filter_kernels import clear_of_disks
from irl.sampler.kernels import relax_line, viable_pairs, walk


@dataclass(frozen=True, eq=False)
class PathSet:
    """Piecewise-linear paths in Frenet coordinates of the reference path."""

    s: np.ndarray          # (Kn,) station arc lengths on the reference (s[0] = the start)
    d: np.ndarray          # (P, Kn) lateral offsets (d[:, 0] = the start's offset)
    blocked_s: float       # reference arc length of the first fully blocked station (inf if none)

    def subset(self, idx: np.ndarray) -> "PathSet":
        return PathSet(self.s, self.d[idx], self.blocked_s)

    def offset_at(self, s: np.ndarray) -> np.ndarray:
        """Offsets (P, ...) of each path at reference arc lengths ``s`` (...) (held beyond the ends)."""
        s = np.asarray(s, float)
        f = np.clip((s - self.s[0]) / (self.s[1] - self.s[0]), 0.0, len(self.s) - 1.0)
        i = np.minimum(f.astype(int), len(self.s) - 2)
        u = f - i
        return self.d[:, i] * (1 - u) + self.d[:, i + 1] * u


def extend_reference(ref: ReferencePath, length: float, step: float = 1.0) -> ReferencePath:
    """The reference path continued straight along its last heading up to ``length`` (if it is shorter)."""
    if ref.length >= length:
        return ref
    extra = np.arange(step, length - ref.length + step, step)
    h = ref.heading[-1]
    tail = ref.xy[-1] + extra[:, None] * np.array([np.cos(h), np.sin(h)])
    return ReferencePath(np.r_[ref.xy, tail], np.r_[ref.left_width, np.full(len(extra), ref.left_width[-1])],
                         np.r_[ref.right_width, np.full(len(extra), ref.right_width[-1])], ref.lanelet_ids)


def sample_paths(ref: ReferencePath, s0: float, d0: float, s_end: float, ego_width: float, ego_radius: float,
                 obstacle_xy: np.ndarray, obstacle_r: np.ndarray, cfg: PathConfig,
                 rng: np.random.Generator) -> PathSet:
    """Paths from (s0, d0) to ``s_end`` on ``ref`` avoiding obstacle disks (O, 2) with radii (O,).

    ``ego_radius`` is the radius of the ego's disk cover (see :mod:`.collision`).
    """
    if cfg.knot_spacing <= 0 or cfg.lateral_step <= 0:
        raise ValueError(f"knot_spacing and lateral_step must be positive, got {cfg.knot_spacing}, {cfg.lateral_step}")
    n_knots = max(2, int(np.ceil((s_end - s0) / cfg.knot_spacing)) + 1)
    s = s0 + cfg.knot_spacing * np.arange(n_knots)
    left, right = ref.width_at(s)
    half = ego_width / 2 + cfg.boundary_margin
    room_l, room_r = left - half, right - half                       # (Kn,) room of the ego's centre
    nl = int(np.floor(max(room_l.max(), 0) / cfg.lateral_step + 1e-9))
    nr = int(np.floor(max(room_r.max(), 0) / cfg.lateral_step + 1e-9))
    g = cfg.lateral_step * np.arange(-nr, nl + 1)                    # (G,) lateral grid, includes 0
    G = len(g)
    inroom = (g[None] <= room_l[:, None] + 1e-9) & (-g[None] <= room_r[:, None] + 1e-9)
    inroom[:, nr] = True                                             # the centre line is always allowed
    side_room = np.where(g[None] > 0, room_l[:, None], room_r[:, None])
    f_attract = np.abs(g)[None] / np.maximum(side_room, cfg.lateral_step)   # (Kn, G)
    i0 = int(np.clip(np.round(d0 / cfg.lateral_step) + nr, 0, G - 1))

    nodes = ref.frenet_point(np.broadcast_to(s[:, None], (n_knots, G)), np.broadcast_to(g[None], (n_knots, G)))
    obstacle_xy = np.asarray(obstacle_xy, float).reshape(-1, 2)
    obstacle_r = np.asarray(obstacle_r, float).reshape(-1)
    clear = _clearance(nodes, obstacle_xy, obstacle_r + ego_radius)   # (Kn, G)
    # IN/OUT edges: points along each edge between consecutive stations, (Kn-1, G, G) free flags
    fr = np.linspace(0.0, 1.0, max(2, int(np.ceil(cfg.knot_spacing / 1.0)) + 1))[1:-1]
    edge_free = np.ones((n_knots - 1, G, G), bool)
    if len(obstacle_xy):
        for u in fr:
            su = s[:-1] + u * cfg.knot_spacing
            du = (1 - u) * g[:, None] + u * g[None, :]
            pts = ref.frenet_point(np.broadcast_to(su[:, None, None], (n_knots - 1, G, G)),
                                   np.broadcast_to(du[None], (n_knots - 1, G, G)))
            edge_free &= clear_of_disks(np.ascontiguousarray(pts, float).reshape(-1, 2), obstacle_xy,
                                        obstacle_r + ego_radius).reshape(edge_free.shape)
    step_ok = np.abs(g[:, None] - g[None, :]) <= cfg.max_lateral_change + 1e-9   # (G, G)
    # the contraction (Kn-2, G, G, G) is computed by the compiled search where it asks, never stored
    band = (np.ascontiguousarray(nodes, float), float(cfg.contract_scale), float(cfg.w_contract))

    blocked = ~(clear > 0)[:, :].any(1) if len(obstacle_xy) else np.zeros(n_knots, bool)
    blocked[0] = False
    # relaxations when no path reaches the end: let paths through fully blocked stations (the speed
    # step then stops before them), then drop obstacles, threshold and room (the space-time check remains)
    for level in range(3):
        cl, ef, thr, ir = clear.copy(), edge_free.copy(), cfg.f_threshold, inroom
        if level == 1:
            cl[blocked] = np.inf
            ef[blocked[:-1] | blocked[1:]] = True
        elif level == 2:
            cl[:], ef[:], thr, ir = np.inf, True, np.inf, np.ones_like(inroom)
        f_repel = np.where(cl > 0, cfg.repel_distance / np.maximum(cl, 1e-12), np.inf)
        f_repel[~np.isfinite(cl)] = 0.0
        f_unary = cfg.w_repel * f_repel + cfg.w_attract * f_attract      # (Kn, G)
        pair_ok = ef & step_ok[None] & ir[:-1, :, None] & ir[1:, None, :] & (cl[1:, None, :] > 0)
        viable = viable_pairs(*band, pair_ok, f_unary, float(thr))
        if viable[0, i0].any():
            break
    blocked_s = float(s[np.argmax(blocked)]) if level == 1 and blocked.any() else np.inf

    targets = _targets(ref, s, g, room_l, room_r, n_knots, d0, cfg, rng)
    paths = [walk(viable, *band, f_unary, g, float(thr), i0, np.asarray(t, float)) for t in targets]
    d = np.unique(np.array(paths), axis=0)
    d = g[d]
    d[:, 0] = d0                                                    # the start is the ego's own offset
    return PathSet(s, d, blocked_s)


def _clearance(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Distance from points (..., 2) to the nearest disk edge (inf without disks)."""
    if len(centres) == 0:
        return np.full(points.shape[:-1], np.inf)
    d = np.sqrt(((points[..., None, :] - centres) ** 2).sum(-1)) - radii
    return d.min(-1)


def racing_line(ref: ReferencePath, s: np.ndarray, room_l: np.ndarray, room_r: np.ndarray,
                iterations: int = 300, d0: float = 0.0) -> np.ndarray:
    """Offsets (Kn,) of the least-curvature line inside the room from offset ``d0``: an elastic band
    relaxed by contraction alone (drivers cut a roundabout's ring to keep their lateral acceleration low)."""
    p, h = ref.point(s)
    nrm = np.stack([-np.sin(h), np.cos(h)], -1)
    lo, hi = -np.maximum(room_r, 0.0), np.maximum(room_l, 0.0)
    d = np.clip(np.full(len(s), float(d0)), lo, hi)
    d[0] = d0
    c = lambda x: np.ascontiguousarray(x, float)   # noqa: E731
    relax_line(c(p[:, 0]), c(p[:, 1]), c(nrm[:, 0]), c(nrm[:, 1]), c(lo), c(hi), float(d0), int(iterations), d)
    return d


def _targets(ref, s, g, room_l, room_r, n_knots, d0, cfg, rng):
    """Target offsets (n_paths, Kn): constant offsets across the lane, fractions of the racing line,
    then random ones; each leaves the start offset ``d0`` gradually (over ``approach_length``), as
    drivers drift across a lane rather than jump."""
    lo, hi = -min(cfg.target_spread, room_r.min()), min(cfg.target_spread, room_l.min())
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    fade = np.exp(-(s - s[0]) / max(cfg.approach_length, 1e-9))          # 1 at the start, -> 0
    const = np.linspace(lo, hi, cfg.n_offset_paths) if cfg.n_offset_paths > 1 else np.zeros(cfg.n_offset_paths)
    out = [c + (d0 - c) * fade for c in const]
    if cfg.racing_fractions:
        line = racing_line(ref, s, room_l, room_r, d0=d0)
        out += [f * line + (1 - f) * d0 * fade for f in cfg.racing_fractions]
    every = max(1, cfg.random_target_every)
    knots = np.r_[np.arange(0, n_knots, every), n_knots - 1]
    for _ in range(cfg.n_random_paths):
        draws = rng.uniform(lo, hi, size=len(knots))
        draws[0] = d0
        out.append(np.interp(np.arange(n_knots), knots, draws))
    return out
