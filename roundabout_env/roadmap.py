"""Lanelet2 roundabout maps: lanelets, routing graph, ring, arms, routes, merge points, speed limit.

Everything is derived from the routing graph, not from coordinates, so that it
holds on any roundabout map: the ring is the longest simple cycle of the
successor graph; entry (exit) arms are the chains of single predecessors
(successors) of ring lanelets, labelled by their compass bearing from the ring
centre; a merge is where an entry's last lanelet flows into a ring lanelet.
"""
from __future__ import annotations

import heapq
import math
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from roundabout_env.errors import DataError
from roundabout_env.geometry import project_to_polyline
from roundabout_env.reference import ReferencePath, arc_length, resample_polyline

COMPASS = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")  # anticlockwise from east, 45 degrees apart
_SPEED_UNITS = {"mph": 0.44704, "kmh": 1 / 3.6, "km/h": 1 / 3.6, "mps": 1.0, "m/s": 1.0}


@dataclass(frozen=True, eq=False)
class Lane:
    """One lanelet: centreline and bounds as (n, 2) polylines, graph neighbours by id."""

    id: int
    centerline: np.ndarray
    left: np.ndarray
    right: np.ndarray
    successors: tuple[int, ...]
    predecessors: tuple[int, ...]
    # side neighbours driving the same way: those the routing graph lets a vehicle change into, and
    # those that share a bound it may not cross (a solid line, which drivers still cross)
    lane_changes: tuple[int, ...] = ()
    adjacent: tuple[int, ...] = ()

    @property
    def neighbours(self) -> tuple[int, ...]:
        return self.lane_changes + self.adjacent

    @cached_property
    def length(self) -> float:
        return float(arc_length(self.centerline)[-1])

    @cached_property
    def width(self) -> float:
        """Mean distance between the bounds, measured at the centreline points."""
        from roundabout_env.geometry import distance_to_polyline
        return float(np.mean(distance_to_polyline(self.centerline, self.left)
                             + distance_to_polyline(self.centerline, self.right)))

    @cached_property
    def polygon(self) -> np.ndarray:
        return np.r_[self.left, self.right[::-1]]


@dataclass(frozen=True)
class Merge:
    """An entry flowing into the ring: the conflict between entering and circulating vehicles."""

    arm: str              # entry arm label
    entry_lanelet: int    # the entry's last lanelet (the one that yields)
    ring_lanelet: int     # the ring lanelet it flows into (the merge lanelet)
    ring_predecessor: int  # the ring lanelet circulating traffic comes from
    xy: tuple[float, float]  # merge point: where the entry's centreline joins the ring's
    # per ring lane: (a lanelet of that lane beside the merge lanelet, its conflict point: the point of its
    # centreline nearest the merge point); the merge lanelet's own lane first
    conflicts: tuple[tuple[int, tuple[float, float]], ...] = ()


@dataclass(frozen=True)
class RightOfWay:
    id: int
    yield_lanelets: tuple[int, ...]
    right_of_way_lanelets: tuple[int, ...]


class RoadMap:
    """A loaded Lanelet2 roundabout map (local metric frame, UTM projection with origin 0, 0)."""

    def __init__(self, lanelets: dict[int, Lane], speed_limit: float,
                 right_of_way: tuple[RightOfWay, ...] = (), path: str = ""):
        self.lanelets = lanelets
        self.speed_limit = speed_limit
        self.right_of_way = right_of_way
        self.path = path
        if not lanelets:
            raise DataError(path, "map has no lanelets")

    def __repr__(self) -> str:
        return (f"RoadMap({Path(self.path).name!r}, {len(self.lanelets)} lanelets, ring {len(self.ring)}, "
                f"entries {sorted(self.entries)}, exits {sorted(self.exits)})")

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | Path) -> "RoadMap":
        import lanelet2
        import lanelet2.routing as routing
        import lanelet2.traffic_rules as traffic_rules
        from lanelet2.io import Origin
        from lanelet2.projection import UtmProjector

        path = Path(path)
        if not path.is_file():
            raise DataError(path, "map file not found")
        try:   # Lanelet2 reports an unreadable file as "File was not found", naming nothing
            with open(path, "rb") as f:
                f.read(1)
        except OSError as e:
            raise DataError(path, f"cannot read the map file ({e.strerror or e})") from None
        try:
            lmap, errors = lanelet2.io.loadRobust(str(path), UtmProjector(Origin(0, 0)))
        except RuntimeError as e:
            raise DataError(path, f"Lanelet2 could not load the map ({e})") from None
        if len(lmap.laneletLayer) == 0:
            raise DataError(path, "Lanelet2 found no lanelets" + (f" ({errors[0]})" if errors else ""))
        rules = traffic_rules.create(traffic_rules.Locations.Germany, traffic_rules.Participants.Vehicle)
        graph = routing.RoutingGraph(lmap, rules)

        def xy(ls) -> np.ndarray:
            return np.array([[p.x, p.y] for p in ls], dtype=float)

        def ids(*found) -> tuple[int, ...]:
            return tuple(sorted({f.id for f in found if f is not None}))

        lanes = {}
        for ll in lmap.laneletLayer:
            changes = ids(graph.left(ll), graph.right(ll))
            lanes[ll.id] = Lane(ll.id, xy(ll.centerline), xy(ll.leftBound), xy(ll.rightBound),
                                ids(*graph.following(ll)), ids(*graph.previous(ll)), changes,
                                tuple(i for i in ids(graph.adjacentLeft(ll), graph.adjacentRight(ll))
                                      if i not in changes))
        speed, rows = None, []
        for reg in lmap.regulatoryElementLayer:
            attrs = dict(reg.attributes)
            if attrs.get("subtype") == "speed_limit" and "sign_type" in attrs:
                speed = _parse_speed(attrs["sign_type"], path)
            if hasattr(reg, "yieldLanelets"):
                rows.append(RightOfWay(reg.id, tuple(l.id for l in reg.yieldLanelets()),
                                       tuple(l.id for l in reg.rightOfWayLanelets())))
        if speed is None:
            raise DataError(path, "map has no speed_limit regulatory element with a sign_type")
        return cls(dict(sorted(lanes.items())), speed, tuple(rows), str(path))

    # ------------------------------------------------------------- structure
    @cached_property
    def ring(self) -> tuple[int, ...]:
        """The longest simple cycle of the successor graph (by length), in driving order."""
        ids = list(self.lanelets)
        order = {lid: i for i, lid in enumerate(ids)}
        best, best_len = (), 0.0
        for start in ids:
            # each cycle is found once, from its smallest member
            stack = [(start, (start,), self.lanelets[start].length)]
            while stack:
                node, path, length = stack.pop()
                for nxt in self.lanelets[node].successors:
                    if nxt == start and length > best_len:
                        best, best_len = path, length
                    elif nxt not in path and order[nxt] > order[start]:
                        stack.append((nxt, path + (nxt,), length + self.lanelets[nxt].length))
        if not best:
            raise DataError(self.path, "no ring found: the successor graph has no cycle (not a roundabout map?)")
        return best

    @cached_property
    def ring_lanelets(self) -> frozenset[int]:
        """Every lanelet circulating around the central island: the ring and the lanes beside it."""
        return frozenset(self.ring).union(*(sum(self.side_neighbours(r), ()) for r in self.ring))

    @cached_property
    def ring_lanes(self) -> int:
        """The most lanes side by side anywhere on the ring."""
        return 1 + max(sum(len(s) for s in self.side_neighbours(r)) for r in self.ring)

    def arm_lanes(self, arms: dict[str, tuple[int, ...]]) -> dict[str, list[str]]:
        """Arms grouped into approaches: arms whose lanelets lie side by side are lanes of one approach,
        named after its first arm."""
        groups: list[list[str]] = []
        for label, chain in arms.items():
            beside = {n for lid in chain for n in self.lanelets[lid].neighbours}
            hit = [g for g in groups if any(beside & set(arms[x]) for x in g)]
            merged = [label] + [x for g in hit for x in g]
            groups = [g for g in groups if g not in hit] + [sorted(merged, key=lambda x: (len(x), x))]
        return {g[0]: g for g in sorted(groups)}

    @cached_property
    def ring_length(self) -> float:
        return float(sum(self.lanelets[i].length for i in self.ring))

    @cached_property
    def center(self) -> np.ndarray:
        """Centroid of the area enclosed by the ring centreline."""
        pts = np.concatenate([self.lanelets[i].centerline for i in self.ring])
        x, y = pts[:, 0], pts[:, 1]
        cross = x * np.roll(y, -1) - np.roll(x, -1) * y
        area = cross.sum() / 2
        return np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (6 * area)

    @cached_property
    def ring_radius(self) -> float:
        pts = np.concatenate([self.lanelets[i].centerline for i in self.ring])
        return float(np.hypot(*(pts - self.center).T).mean())

    @cached_property
    def anticlockwise(self) -> bool:
        pts = np.concatenate([self.lanelets[i].centerline for i in self.ring])
        x, y = pts[:, 0], pts[:, 1]
        return bool((x * np.roll(y, -1) - np.roll(x, -1) * y).sum() > 0)

    def _chains(self, towards_ring: bool) -> list[tuple[int, ...]]:
        ring = self.ring_lanelets      # every ring lane has its entries and exits
        chains = []
        for r in sorted(ring, key=_ring_order(self)):
            lane = self.lanelets[r]
            for first in (lane.predecessors if towards_ring else lane.successors):
                if first in ring:
                    continue
                chain = [first]
                while True:
                    cur = self.lanelets[chain[-1]]
                    nxt = cur.predecessors if towards_ring else cur.successors
                    if len(nxt) != 1 or nxt[0] in ring or nxt[0] in chain:
                        break
                    chain.append(nxt[0])
                chains.append(tuple(reversed(chain)) if towards_ring else tuple(chain))
        return chains

    def _label(self, chains: list[tuple[int, ...]], outer_end: int) -> dict[str, tuple[int, ...]]:
        labelled: dict[str, tuple[int, ...]] = {}
        for chain in sorted(chains, key=lambda c: c[0 if outer_end == 0 else -1]):
            outer = self.lanelets[chain[0] if outer_end == 0 else chain[-1]].centerline[0 if outer_end == 0 else -1]
            label = bearing_label(outer - self.center)
            name, k = label, 2
            while name in labelled:
                name, k = f"{label}{k}", k + 1
            labelled[name] = chain
        return labelled

    @cached_property
    def entries(self) -> dict[str, tuple[int, ...]]:
        """Entry arms: label -> lanelet chain ordered towards the ring."""
        return self._label(self._chains(True), 0)

    @cached_property
    def exits(self) -> dict[str, tuple[int, ...]]:
        """Exit arms: label -> lanelet chain ordered away from the ring."""
        return self._label(self._chains(False), -1)

    def arm_of(self, lanelet: int) -> tuple[str | None, str | None]:
        """(entry label, exit label) of the arms containing a lanelet (None where it is in neither)."""
        ent = next((k for k, c in self.entries.items() if lanelet in c), None)
        ext = next((k for k, c in self.exits.items() if lanelet in c), None)
        return ent, ext

    @cached_property
    def merges(self) -> tuple[Merge, ...]:
        ring = self.ring_lanelets
        out = []
        for arm, chain in self.entries.items():
            last = chain[-1]
            for r in self.lanelets[last].successors:
                if r not in ring:
                    continue
                pred = (self.ring[self.ring.index(r) - 1] if r in self.ring
                        else next(p for p in self.lanelets[r].predecessors if p in ring))
                xy = self.lanelets[r].centerline[0]
                conflicts = [(r, tuple(float(v) for v in xy))]
                for lane in sum(self.side_neighbours(r), ()):
                    line = self.lanelets[lane].centerline
                    s_q, s_line = project_to_polyline(xy[None], line)[1][0], arc_length(line)
                    conflicts.append((lane, (float(np.interp(s_q, s_line, line[:, 0])),
                                             float(np.interp(s_q, s_line, line[:, 1])))))
                out.append(Merge(arm, last, r, pred, tuple(float(v) for v in xy), tuple(conflicts)))
        return tuple(out)

    def merge_into(self, ring_lanelet: int) -> list[Merge]:
        return [m for m in self.merges if m.ring_lanelet == ring_lanelet]

    # ---------------------------------------------------------------- routes
    def shortest_path(self, start: int, goal: int) -> tuple[int, ...] | None:
        """Lanelet sequence from start to goal along successors, shortest by length (Dijkstra)."""
        dist, prev = {start: 0.0}, {}
        heap = [(0.0, start)]
        while heap:
            d, node = heapq.heappop(heap)
            if node == goal:
                path = [goal]
                while path[-1] != start:
                    path.append(prev[path[-1]])
                return tuple(reversed(path))
            if d > dist.get(node, math.inf):
                continue
            for nxt in self.lanelets[node].successors:
                nd = d + self.lanelets[node].length
                if nd < dist.get(nxt, math.inf):
                    dist[nxt], prev[nxt] = nd, node
                    heapq.heappush(heap, (nd, nxt))
        return None

    def route(self, entry: str, exit: str) -> tuple[int, ...]:
        """The lanelets from the outer end of an entry arm to the outer end of an exit arm."""
        if entry not in self.entries:
            raise ValueError(f"unknown entry arm {entry!r}; map has {sorted(self.entries)}")
        if exit not in self.exits:
            raise ValueError(f"unknown exit arm {exit!r}; map has {sorted(self.exits)}")
        path = self.shortest_path(self.entries[entry][0], self.exits[exit][-1])
        if path is None:
            raise ValueError(f"no route from entry {entry} to exit {exit}")
        return path

    @cached_property
    def routes(self) -> dict[tuple[str, str], tuple[int, ...]]:
        """Every drivable (entry, exit) pair and its lanelets."""
        out = {}
        for e in self.entries:
            for x in self.exits:
                path = self.shortest_path(self.entries[e][0], self.exits[x][-1])
                if path is not None:
                    out[(e, x)] = path
        return out

    def opposite_routes(self, tolerance_deg: float = 30.0) -> list[tuple[str, str]]:
        """Routes between arms whose bearings from the centre are about 180 degrees apart."""
        out = []
        for (e, x) in self.routes:
            a = self.lanelets[self.entries[e][0]].centerline[0] - self.center
            b = self.lanelets[self.exits[x][-1]].centerline[-1] - self.center
            ang = abs(math.degrees(math.atan2(a[0] * b[1] - a[1] * b[0], a @ b)))
            if ang >= 180 - tolerance_deg:
                out.append((e, x))
        return out

    def side_neighbours(self, lanelet: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(left, right) lanes beside a lanelet driving the same way, nearest first (transitively)."""
        lane = self.lanelets[lanelet]
        mid = len(lane.centerline) // 2
        a, b = lane.centerline[max(mid - 1, 0)], lane.centerline[min(mid + 1, len(lane.centerline) - 1)]
        sides: tuple[list[int], list[int]] = ([], [])
        seen, todo = {lanelet}, list(lane.neighbours)
        while todo:
            n = todo.pop(0)
            if n in seen:
                continue
            seen.add(n)
            c = self.lanelets[n].centerline[len(self.lanelets[n].centerline) // 2] - a
            sides[0 if (b - a)[0] * c[1] - (b - a)[1] * c[0] > 0 else 1].append(n)
            todo += self.lanelets[n].neighbours
        return tuple(sides[0]), tuple(sides[1])

    def reference_path(self, lanelets: tuple[int, ...] | list[int], step: float = 1.0) -> ReferencePath:
        """The centreline of a lanelet sequence, resampled every ``step`` m, with lateral room per station.

        A lane change (a step to a side neighbour) is a smooth blend from the first lane's centreline to
        the second's over the first lane's length (quintic weights: heading and curvature stay
        continuous). The room spans every lane beside the station's lanelet that drives the same way.
        """
        from roundabout_env.geometry import distance_to_polyline
        parts, k = [], 0
        while k < len(lanelets):
            j = k
            while j + 1 < len(lanelets) and lanelets[j + 1] in self.lanelets[lanelets[j]].neighbours:
                j += 1
            c = self.lanelets[lanelets[k]].centerline
            if j > k:
                c = blend_centrelines(c, self.lanelets[lanelets[j]].centerline)
            parts.append(c if k == 0 else c[1:])
            k = j + 1
        xy = resample_polyline(np.concatenate(parts), step)
        # room to the bounds of the lanelet each station lies on (the nearest of the sequence)
        _, owner = _owner_lanelets(xy, [self.lanelets[i] for i in lanelets])
        lw, rw = np.empty(len(xy)), np.empty(len(xy))
        for k, lid in enumerate(lanelets):
            sel = owner == k
            if sel.any():
                lane = self.lanelets[lid]
                left, right = self.side_neighbours(lid)
                lw[sel] = distance_to_polyline(xy[sel], lane.left) + sum(self.lanelets[n].width for n in left)
                rw[sel] = distance_to_polyline(xy[sel], lane.right) + sum(self.lanelets[n].width for n in right)
        return ReferencePath(xy, lw, rw, tuple(lanelets))


def blend_centrelines(a: np.ndarray, b: np.ndarray, n: int = 50) -> np.ndarray:
    """A path from the start of centreline a to the end of centreline b beside it: the same fraction of
    each one's arc length, weighted by 10u^3 - 15u^4 + 6u^5 (zero slope and curvature change at both ends)."""
    u = np.linspace(0.0, 1.0, n)
    pa, pb = (np.c_[np.interp(u * s[-1], s, c[:, 0]), np.interp(u * s[-1], s, c[:, 1])]
              for c, s in ((a, arc_length(a)), (b, arc_length(b))))
    w = (u ** 3 * (10 - 15 * u + 6 * u ** 2))[:, None]
    return (1 - w) * pa + w * pb


def _ring_order(m: RoadMap):
    """Sort key of ring lanelets: the ring's own in driving order, then the lanes beside them (by id), so
    that on a one-lane ring the arms are found in the order they always were."""
    pos = {lid: k for k, lid in enumerate(m.ring)}
    return lambda lid: (pos.get(lid, len(pos)), lid)


def _owner_lanelets(xy: np.ndarray, lanes: list[Lane]) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the index of the lane in the sequence whose centreline is nearest (in order)."""
    from roundabout_env.geometry import distance_to_polyline
    d = np.stack([distance_to_polyline(xy, lane.centerline) for lane in lanes], 1)
    return d.min(1), d.argmin(1)


def bearing_label(vec: np.ndarray) -> str:
    """Compass label (E, NE, N, ...) of a direction in the map frame (x east, y north)."""
    ang = math.degrees(math.atan2(vec[1], vec[0])) % 360
    return COMPASS[int(((ang + 22.5) % 360) // 45)]


def _parse_speed(sign: str, path) -> float:
    m = re.fullmatch(r"\s*([0-9.]+)\s*([a-z/]+)\s*", sign.lower())
    if not m or m.group(2) not in _SPEED_UNITS:
        raise DataError(path, f"speed limit sign_type {sign!r} not understood (expected e.g. '25mph' or '50kmh')")
    return float(m.group(1)) * _SPEED_UNITS[m.group(2)]
