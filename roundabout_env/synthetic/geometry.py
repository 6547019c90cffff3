"""Exact plane geometry of the synthetic roundabout: lanelet centrelines and bounds from lines and arcs.

Each arm lane joins the ring along a circular fillet that is tangent both to the straight
arm lane and (externally) to the ring centreline, so the entry meets the ring tangentially
and all bounds of the entry, the ring lanelet before the merge and the merge lanelet meet on
one line through the ring centre. Exits mirror the entries.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import brentq

from roundabout_env.synthetic.config import ARM_ANGLE, ARMS, SyntheticConfig

# lanelet roles
ENTRY, EXIT, RING = "entry", "exit", "ring"


@dataclass(frozen=True)
class Line:
    p0: tuple[float, float]
    p1: tuple[float, float]

    @property
    def length(self) -> float:
        return float(np.hypot(self.p1[0] - self.p0[0], self.p1[1] - self.p0[1]))

    def sample(self, u: np.ndarray, half_width: float):
        p0, p1 = np.asarray(self.p0), np.asarray(self.p1)
        t = (p1 - p0) / self.length
        c = p0 + np.outer(u, p1 - p0)
        n = np.array([-t[1], t[0]])                 # left normal
        return c, c + half_width * n, c - half_width * n


@dataclass(frozen=True)
class Arc:
    centre: tuple[float, float]
    radius: float
    theta0: float
    theta1: float                                   # > theta0: anticlockwise travel

    @property
    def length(self) -> float:
        return abs(self.theta1 - self.theta0) * self.radius

    def sample(self, u: np.ndarray, half_width: float):
        th = self.theta0 + u * (self.theta1 - self.theta0)
        e = np.c_[np.cos(th), np.sin(th)]
        c0 = np.asarray(self.centre)
        # the left of an anticlockwise arc points to its centre
        sgn = 1.0 if self.theta1 > self.theta0 else -1.0
        return (c0 + self.radius * e, c0 + (self.radius - sgn * half_width) * e,
                c0 + (self.radius + sgn * half_width) * e)


@dataclass(frozen=True)
class LaneletGeometry:
    """One lanelet: centreline and bounds (K, 2), its role and arm, and the bound types (left, right)."""

    name: str
    role: str
    arm: str
    centre: np.ndarray
    left: np.ndarray
    right: np.ndarray
    left_type: tuple[str, str]      # (type, subtype); subtype "" for none
    right_type: tuple[str, str]

    @property
    def length(self) -> float:
        return float(np.hypot(*np.diff(self.centre, axis=0).T).sum())


def _sample(prims, half_width: float, spacing: float):
    """Centre/left/right of a chain of primitives, sampled about every ``spacing`` m on arcs."""
    cs, ls, rs = [], [], []
    for k, p in enumerate(prims):
        n = 1 if isinstance(p, Line) else max(int(np.ceil(p.length / spacing)), 2)
        u = np.linspace(0.0, 1.0, n + 1)
        if k > 0:
            u = u[1:]                                # the joint is the previous piece's last point
        c, l, r = p.sample(u, half_width)
        cs.append(c), ls.append(l), rs.append(r)
    return np.vstack(cs), np.vstack(ls), np.vstack(rs)


def _rot(phi: float) -> np.ndarray:
    return np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])


@dataclass(frozen=True)
class RoundaboutGeometry:
    """All lanelets of the synthetic roundabout, in the local metric frame of the map."""

    config: SyntheticConfig

    # --- the fillet construction in an arm's own frame (x outward along the arm, y to the ring's flow side) ---
    @cached_property
    def fillet(self) -> dict:
        cfg = self.config
        R, o, re, hw = cfg.ring_radius, cfg.arm_offset, cfg.entry_radius, cfg.lane_width / 2
        xc = np.sqrt((R + re) ** 2 - (o + re) ** 2)    # fillet centre at (xc, o + re), |centre| = R + re
        fc = np.array([xc, o + re])
        alpha = float(np.arctan2(fc[1], fc[0]))        # ring angle of the tangent point from the arm axis
        theta_t = float(np.arctan2(-fc[1], -fc[0]))    # fillet angle of the tangent point
        # yield line: where the entry's left bound crosses the ring's outer bound (the lanes start to overlap)
        f = lambda th: np.hypot(*(fc + (re + hw) * np.array([np.cos(th), np.sin(th)]))) - (R + hw - cfg.yield_overlap)
        theta_y = float(brentq(f, theta_t + 1e-9, -np.pi / 2))
        return dict(xc=xc, fc=fc, alpha=alpha, theta_t=theta_t, theta_y=theta_y)

    @property
    def alpha(self) -> float:
        return self.fillet["alpha"]

    def _to_world(self, arm: str, prim):
        """A primitive from the arm frame to the world frame."""
        phi = np.radians(ARM_ANGLE[arm])
        Rm, c = _rot(phi), np.asarray(self.config.centre)
        if isinstance(prim, Line):
            return Line(tuple(c + Rm @ prim.p0), tuple(c + Rm @ prim.p1))
        return Arc(tuple(c + Rm @ np.asarray(prim.centre)), prim.radius, prim.theta0 + phi, prim.theta1 + phi)

    @cached_property
    def lanelets(self) -> dict[str, LaneletGeometry]:
        cfg, fl = self.config, self.fillet
        o, re, hw, L = cfg.arm_offset, cfg.entry_radius, cfg.lane_width / 2, cfg.arm_length
        xc, fc, th_t, th_y = fl["xc"], fl["fc"], fl["theta_t"], fl["theta_y"]
        fillet_len = re * (-np.pi / 2 - th_t)
        x_out = xc + (L - fillet_len)                   # outer end of the arm
        x_split = xc + min(15.0, 0.4 * (x_out - xc))     # outer lanelet / approach lanelet
        curb, dashed, virtual = ("curbstone", "low"), ("line_thin", "dashed"), ("virtual", "")
        out: dict[str, LaneletGeometry] = {}

        def add(name, role, arm, prims, lt, rt):
            c, l, r = _sample([self._to_world(arm, p) for p in prims], hw, cfg.point_spacing)
            out[name] = LaneletGeometry(name, role, arm, c, l, r, lt, rt)

        fc_x = (fc[0], -fc[1])                            # exit fillet centre (mirror image)
        for arm in ARMS:
            add(f"{arm}_entry_1", ENTRY, arm, [Line((x_out, o), (x_split, o))], curb, curb)
            add(f"{arm}_entry_2", ENTRY, arm, [Line((x_split, o), (xc, o)),
                                               Arc(tuple(fc), re, -np.pi / 2, th_y)], curb, curb)
            add(f"{arm}_entry_3", ENTRY, arm, [Arc(tuple(fc), re, th_y, th_t)], virtual, curb)
            add(f"{arm}_exit_1", EXIT, arm, [Arc(fc_x, re, -th_t, -th_y)], virtual, curb)
            add(f"{arm}_exit_2", EXIT, arm, [Arc(fc_x, re, -th_y, np.pi / 2),
                                             Line((xc, -o), (x_split, -o))], curb, curb)
            add(f"{arm}_exit_3", EXIT, arm, [Line((x_split, -o), (x_out, -o))], curb, curb)
        a = self.alpha
        for k, arm in enumerate(ARMS):
            nxt_alpha = np.pi / 2 - a                    # next arm's diverge, relative to this arm
            ring = {f"{arm}_ring_before": (-a, 0.0, dashed),     # after this arm's diverge
                    f"{arm}_ring_merge_in": (0.0, a, dashed),    # the ring lanelet entering the merge
                    f"{arm}_ring_merge": (a, nxt_alpha, curb)}   # the merge lanelet
            for name, (t0, t1, rt) in ring.items():
                add(name, RING, arm, [Arc((0.0, 0.0), cfg.ring_radius, t0, t1)], curb, rt)
        return out

    # --- topology ---
    def entry_chain(self, arm: str) -> list[str]:
        return [f"{arm}_entry_{k}" for k in (1, 2, 3)]

    def exit_chain(self, arm: str) -> list[str]:
        return [f"{arm}_exit_{k}" for k in (1, 2, 3)]

    def ring_cycle(self) -> list[str]:
        """Ring lanelets in driving (anticlockwise) order, starting after the E diverge."""
        return [f"{arm}_ring_{p}" for arm in ARMS for p in ("before", "merge_in", "merge")]

    def route(self, entry: str, exit: str) -> list[str]:
        """Lanelet names from the outer end of ``entry`` to the outer end of ``exit`` (no U-turns)."""
        if entry not in ARMS or exit not in ARMS:
            raise ValueError(f"unknown arm {entry if entry not in ARMS else exit!r}; arms are {', '.join(ARMS)}")
        if entry == exit:
            raise ValueError(f"route {entry}->{exit} is a U-turn, which the synthetic traffic does not drive")
        i, j = ARMS.index(entry), ARMS.index(exit)
        names = self.entry_chain(entry) + [f"{entry}_ring_merge"]
        k = (i + 1) % 4
        while k != j:
            names += [f"{ARMS[k]}_ring_{p}" for p in ("before", "merge_in", "merge")]
            k = (k + 1) % 4
        return names + self.exit_chain(exit)

    def merge_point(self, arm: str) -> np.ndarray:
        """Where ``arm``'s entry joins the ring (start of its merge lanelet), world frame."""
        return self.lanelets[f"{arm}_ring_merge"].centre[0]
