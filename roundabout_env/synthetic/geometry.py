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
CURB, DASHED, SOLID, VIRTUAL = ("curbstone", "low"), ("line_thin", "dashed"), ("line_thin", "solid"), ("virtual", "")


def lanelet_name(arm: str, part: str, lane: int = 0) -> str:
    """``E_entry_1`` for lane 0 (the only lane of a single-lane roundabout), ``E_entry_1@1`` for lane 1."""
    return f"{arm}_{part}" + (f"@{lane}" if lane else "")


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
    part: str = ""                  # the lanelet's place along its arm or ring: "entry_1", ..., "ring_merge"
    lane: int = 0                   # its lane, from the left (0: an arm's left lane, the ring's inner lane)

    @property
    def length(self) -> float:
        return float(np.hypot(*np.diff(self.centre, axis=0).T).sum())


def _counts(prims, spacing: float) -> list[int]:
    """Pieces per primitive: one per line, about every ``spacing`` m on arcs."""
    return [1 if isinstance(p, Line) else max(int(np.ceil(p.length / spacing)), 2) for p in prims]


def _sample(prims, half_width: float, counts: list[int]):
    """Centre/left/right of a chain of primitives, each cut into ``counts`` pieces."""
    cs, ls, rs = [], [], []
    for k, (p, n) in enumerate(zip(prims, counts)):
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
        o, re, hw = cfg.arm_offset, cfg.entry_radius, cfg.lane_width / 2
        # the fillets of an arm's lanes are concentric (lane_width apart), so the arm's lane 0 joins the
        # ring lane that the arm's lanes, joining the outermost ring lanes, leave for it
        R = cfg.ring_radius + (cfg.ring_lanes - cfg.arm_lanes) * cfg.lane_width
        xc = np.sqrt((R + re) ** 2 - (o + re) ** 2)    # fillet centre at (xc, o + re), |centre| = R + re
        fc = np.array([xc, o + re])
        alpha = float(np.arctan2(fc[1], fc[0]))        # ring angle of the tangent point from the arm axis
        theta_t = float(np.arctan2(-fc[1], -fc[0]))    # fillet angle of the tangent point
        # yield line: where the entry's left bound crosses the ring's outer bound (the lanes start to overlap)
        outer = cfg.ring_radius + (cfg.ring_lanes - 1) * cfg.lane_width + hw - cfg.yield_overlap
        f = lambda th: np.hypot(*(fc + (re + hw) * np.array([np.cos(th), np.sin(th)]))) - outer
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
        o, re, hw, L, w = cfg.arm_offset, cfg.entry_radius, cfg.lane_width / 2, cfg.arm_length, cfg.lane_width
        xc, fc, th_t, th_y = fl["xc"], fl["fc"], fl["theta_t"], fl["theta_y"]
        fillet_len = re * (-np.pi / 2 - th_t)
        x_out = xc + (L - fillet_len)                   # outer end of the arm
        x_split = xc + min(15.0, 0.4 * (x_out - xc))     # outer lanelet / approach lanelet
        out: dict[str, LaneletGeometry] = {}

        def add(part, role, arm, prims_of, lanes, left, divider, right):
            """The lanes of one stretch, side by side; ``prims_of(k)``: lane k's primitives in the arm frame.
            Every lane's arcs have as many points as the longest one's, so that neighbours share the divider."""
            prims = [[self._to_world(arm, p) for p in prims_of(k)] for k in range(lanes)]
            counts = np.max([_counts(p, cfg.point_spacing) for p in prims], axis=0).tolist()
            for k in range(lanes):
                c, l, r = _sample(prims[k], hw, counts)
                name = lanelet_name(arm, part, k)
                out[name] = LaneletGeometry(name, role, arm, c, l, r, left if k == 0 else divider,
                                            right if k == lanes - 1 else divider, part, k)

        fc_x = (fc[0], -fc[1])                            # exit fillet centre (mirror image)
        n = cfg.arm_lanes
        for arm in ARMS:   # an arm's lane k lies k lane widths further from its axis, on a k lane widths tighter fillet
            add("entry_1", ENTRY, arm, lambda k: [Line((x_out, o + k * w), (x_split, o + k * w))], n,
                CURB, DASHED, CURB)
            add("entry_2", ENTRY, arm, lambda k: [Line((x_split, o + k * w), (xc, o + k * w)),
                                                  Arc(tuple(fc), re - k * w, -np.pi / 2, th_y)], n, CURB, DASHED, CURB)
            add("entry_3", ENTRY, arm, lambda k: [Arc(tuple(fc), re - k * w, th_y, th_t)], n, VIRTUAL, SOLID, CURB)
            add("exit_1", EXIT, arm, lambda k: [Arc(fc_x, re - k * w, -th_t, -th_y)], n, VIRTUAL, SOLID, CURB)
            add("exit_2", EXIT, arm, lambda k: [Arc(fc_x, re - k * w, -th_y, np.pi / 2),
                                                Line((xc, -o - k * w), (x_split, -o - k * w))], n, CURB, DASHED, CURB)
            add("exit_3", EXIT, arm, lambda k: [Line((x_split, -o - k * w), (x_out, -o - k * w))], n,
                CURB, DASHED, CURB)
        a = self.alpha
        for k, arm in enumerate(ARMS):
            nxt_alpha = np.pi / 2 - a                    # next arm's diverge, relative to this arm
            ring = {"ring_before": (-a, 0.0, DASHED),     # after this arm's diverge
                    "ring_merge_in": (0.0, a, DASHED),    # the ring lanelet entering the merge
                    "ring_merge": (a, nxt_alpha, CURB)}   # the merge lanelet
            for part, (t0, t1, rt) in ring.items():
                add(part, RING, arm, lambda j: [Arc((0.0, 0.0), cfg.ring_radius + j * w, t0, t1)], cfg.ring_lanes,
                    CURB, DASHED, rt)
        return out

    # --- topology ---
    def entry_chain(self, arm: str, lane: int = 0) -> list[str]:
        return [lanelet_name(arm, f"entry_{k}", lane) for k in (1, 2, 3)]

    def exit_chain(self, arm: str, lane: int = 0) -> list[str]:
        return [lanelet_name(arm, f"exit_{k}", lane) for k in (1, 2, 3)]

    def ring_lane_of(self, arm_lane: int) -> int:
        """The ring lane an arm's lane joins (and leaves): the arms' lanes join the outermost ring lanes."""
        return arm_lane + self.config.ring_lanes - self.config.arm_lanes

    def plans(self, entry: str, exit: str) -> list[LanePlan]:
        """The lane plans the traffic drives from ``entry`` to ``exit``.

        Lane use of a multi-lane roundabout that keeps paths from crossing: a right turn enters from the
        right lane and keeps to the outermost ring lane; a left turn enters from the left lane, straight on
        from any; both leave the ring from the innermost lane that has exits (changing to it on their first
        ring lanelet), so that no vehicle drives on in an outer ring lane past an exit while another leaves
        from the lane inside it. A driver may arrive in, and leave in, any lane of the arm (changing lanes
        on the arm's outer lanelet).
        """
        turn = (ARMS.index(exit) - ARMS.index(entry)) % 4          # 1 right, 2 straight, 3 left
        n = self.config.arm_lanes
        lanes = range(n)
        enters = {1: [n - 1], 3: [0]}.get(turn, lanes)
        ring_exit = self.ring_lane_of(n - 1 if turn == 1 else 0)
        return [LanePlan(a, e, ring_exit, x) for e in enters for a in lanes for x in lanes]

    def route(self, entry: str, exit: str, plan: LanePlan | None = None) -> list[str]:
        """Lanelet names from the outer end of ``entry`` to the outer end of ``exit`` (no U-turns).

        A lane change is a lanelet followed by its side neighbour: the change spans that lanelet (as in
        :meth:`RoadMap.reference_path`); on the entry's outer lanelet, on the first ring lanelet (a change
        inwards), on the last one (outwards), on the exit's outer lanelet.
        """
        if entry not in ARMS or exit not in ARMS:
            raise ValueError(f"unknown arm {entry if entry not in ARMS else exit!r}; arms are {', '.join(ARMS)}")
        if entry == exit:
            raise ValueError(f"route {entry}->{exit} is a U-turn, which the synthetic traffic does not drive")
        p = plan or self.plans(entry, exit)[0]
        r0, r1, x = self.ring_lane_of(p.enter), p.ring_exit, p.ring_exit - self.ring_lane_of(0)
        if not (0 <= p.arrive < self.config.arm_lanes and 0 <= p.enter < self.config.arm_lanes
                and 0 <= x < self.config.arm_lanes and 0 <= p.leave < self.config.arm_lanes):
            raise ValueError(f"lane plan {p} does not fit {self.config.arm_lanes} arm and "
                             f"{self.config.ring_lanes} ring lanes")
        i, j = ARMS.index(entry), ARMS.index(exit)
        first, *rest = self.entry_chain(entry, p.enter)
        names = ([lanelet_name(entry, "entry_1", p.arrive)] if p.arrive != p.enter else []) + [first, *rest]
        ring = [(entry, "ring_merge")]
        k = (i + 1) % 4
        while k != j:
            ring += [(ARMS[k], part) for part in ("ring_before", "ring_merge_in", "ring_merge")]
            k = (k + 1) % 4
        # inwards the change is on the first ring lanelet, outwards on the last
        lanes = [[r0]] * len(ring)
        if r1 < r0:
            lanes = [[r0, r1]] + [[r1]] * (len(ring) - 1)
        elif r1 > r0:
            lanes = [[r0]] * (len(ring) - 1) + [[r0, r1]]
        names += [lanelet_name(arm, part, lane) for (arm, part), on in zip(ring, lanes) for lane in on]
        names += self.exit_chain(exit, x)
        return names + ([lanelet_name(exit, "exit_3", p.leave)] if p.leave != x else [])


@dataclass(frozen=True)
class LanePlan:
    """The lanes of one drive: arriving on the entry, entering the ring, leaving the ring, leaving the map."""

    arrive: int = 0         # entry lane at the outer end of the entry arm
    enter: int = 0          # entry lane at the yield line
    ring_exit: int = 0      # ring lane from which it leaves the ring
    leave: int = 0          # exit lane at the outer end of the exit arm
