"""Lanelet2 maps as arrays: lanelets with their routing-graph and geometric neighbours, the speed limit,
shortest paths and reference paths along lanelet sequences.

What the routing graph leaves out but the geometry holds is recorded beside it: the oncoming lane that
shares a bound, and lanelets drawn over each other the same way (forks and merges).
"""
from __future__ import annotations

import heapq
import math
import re
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from roundabout_env.errors import DataError
from roundabout_env.reference import ReferencePath, arc_length, resample_polyline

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
    # lanelets sharing a bound with it that drive the other way: the oncoming lane beside it, which a
    # vehicle crosses to turn into or out of a driveway the map lacks, or to turn round
    oncoming: tuple[int, ...] = ()
    # lanelets overlapping it that go the same way there (lanes that fork or merge drawn over each other),
    # which the routing graph does not connect to it
    overlapping: tuple[int, ...] = ()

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
class RightOfWay:
    id: int
    yield_lanelets: tuple[int, ...]
    right_of_way_lanelets: tuple[int, ...]


class LaneletMap:
    """A loaded Lanelet2 map (local metric frame, UTM projection with origin 0, 0)."""

    def __init__(self, lanelets: dict[int, Lane], speed_limit: float,
                 right_of_way: tuple[RightOfWay, ...] = (), path: str = ""):
        self.lanelets = lanelets
        self.speed_limit = speed_limit
        self.right_of_way = right_of_way
        self.path = path
        if not lanelets:
            raise DataError(path, "map has no lanelets")

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | Path) -> "LaneletMap":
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

        on_bound: dict[int, set[int]] = {}
        for ll in lmap.laneletLayer:
            for bound in (ll.leftBound, ll.rightBound):
                on_bound.setdefault(bound.id, set()).add(ll.id)
        lanes = {}
        for ll in lmap.laneletLayer:
            changes = ids(graph.left(ll), graph.right(ll))
            adjacent = tuple(i for i in ids(graph.adjacentLeft(ll), graph.adjacentRight(ll)) if i not in changes)
            sharing = on_bound[ll.leftBound.id] | on_bound[ll.rightBound.id]
            oncoming = tuple(sorted(i for i in sharing if i != ll.id and i not in changes + adjacent))
            lanes[ll.id] = Lane(ll.id, xy(ll.centerline), xy(ll.leftBound), xy(ll.rightBound),
                                ids(*graph.following(ll)), ids(*graph.previous(ll)), changes, adjacent, oncoming)
        shapes = _shapes(lanes)
        lanes = {lid: replace(lane, overlapping=found) for lid, lane, found in
                 ((lid, lane, _overlapping(lanes, lid, shapes)) for lid, lane in lanes.items())}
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

    # ---------------------------------------------------------------- paths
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


OVERLAP_SHARE = 0.2   # of the smaller lanelet's area: lanelets overlapping less only cross or touch
SAME_WAY = np.radians(30.0)   # rad: the most their directions may differ inside the overlap


def _shapes(lanes: dict[int, Lane]):
    """(ids, valid polygons, their STRtree) of a map's lanelets, in the order of ``lanes``."""
    import shapely
    ids = list(lanes)
    polygons = [shapely.make_valid(shapely.Polygon(lanes[i].polygon)) for i in ids]
    return ids, polygons, shapely.STRtree(polygons)


def _overlapping(lanes: dict[int, Lane], lid: int, shapes=None) -> tuple[int, ...]:
    """The lanelets that overlap lanelet ``lid`` by at least OVERLAP_SHARE of the smaller one's area and whose
    centrelines go within SAME_WAY of its direction inside the overlap, other than its graph neighbours.
    ``shapes``: :func:`_shapes` of ``lanes``, shared by the calls of one map (built here without it)."""
    import shapely
    ids, polygons, tree = shapes or _shapes(lanes)
    lane = lanes[lid]
    me = polygons[ids.index(lid)]
    known = set(lane.successors + lane.predecessors + lane.neighbours + lane.oncoming) | {lid}
    out = []
    # only lanelets that intersect it can overlap it (the tree finds them; sorted: the order of ``lanes``)
    for k in np.sort(tree.query(me, predicate="intersects")):
        other, them = lanes[ids[k]], polygons[k]
        if other.id in known:
            continue
        common = me.intersection(them)
        if common.area < OVERLAP_SHARE * min(me.area, them.area):
            continue
        ways = []
        for line in (lane.centerline, other.centerline):
            d = np.diff(line, axis=0)[shapely.contains(common, shapely.points(line[:-1]))]
            ways.append(np.angle(np.exp(1j * np.arctan2(d[:, 1], d[:, 0])).mean()) if len(d) else None)
        if None not in ways and abs(np.angle(np.exp(1j * (ways[0] - ways[1])))) < SAME_WAY:
            out.append(other.id)
    return tuple(out)


def blend_centrelines(a: np.ndarray, b: np.ndarray, n: int = 50) -> np.ndarray:
    """A path from the start of centreline a to the end of centreline b beside it: the same fraction of
    each one's arc length, weighted by 10u^3 - 15u^4 + 6u^5 (zero slope and curvature change at both ends)."""
    u = np.linspace(0.0, 1.0, n)
    pa, pb = (np.c_[np.interp(u * s[-1], s, c[:, 0]), np.interp(u * s[-1], s, c[:, 1])]
              for c, s in ((a, arc_length(a)), (b, arc_length(b))))
    w = (u ** 3 * (10 - 15 * u + 6 * u ** 2))[:, None]
    return (1 - w) * pa + w * pb


def _owner_lanelets(xy: np.ndarray, lanes: list[Lane]) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the index of the lane in the sequence whose centreline is nearest (in order)."""
    from roundabout_env.geometry import distance_to_polyline
    d = np.stack([distance_to_polyline(xy, lane.centerline) for lane in lanes], 1)
    return d.min(1), d.argmin(1)


def _parse_speed(sign: str, path) -> float:
    m = re.fullmatch(r"\s*([0-9.]+)\s*([a-z/]+)\s*", sign.lower())
    if not m or m.group(2) not in _SPEED_UNITS:
        raise DataError(path, f"speed limit sign_type {sign!r} not understood (expected e.g. '25mph' or '50kmh')")
    return float(m.group(1)) * _SPEED_UNITS[m.group(2)]
