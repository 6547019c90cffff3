"""The roundabout on a Lanelet2 map: ring, ring lanes, arms, merge points, routes between arms.

Everything is derived from the routing graph, not from coordinates, so that it
holds on any roundabout map: the ring is the longest simple cycle of the
successor graph; entry (exit) arms are the chains of single predecessors
(successors) of ring lanelets, labelled by their compass bearing from the ring
centre; a merge is where an entry's last lanelet flows into a ring lanelet.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from roundabout_env.errors import DataError
from roundabout_env.geometry import project_to_polyline
from roundabout_env.lanelets import Lane, LaneletMap, RightOfWay  # noqa: F401 (re-exported: the map's types)
from roundabout_env.reference import arc_length

COMPASS = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")  # anticlockwise from east, 45 degrees apart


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


class RoadMap(LaneletMap):
    """A loaded Lanelet2 roundabout map: its lanelet graph and the roundabout described on it."""

    def __repr__(self) -> str:
        return (f"RoadMap({Path(self.path).name!r}, {len(self.lanelets)} lanelets, ring {len(self.ring)}, "
                f"entries {sorted(self.entries)}, exits {sorted(self.exits)})")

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

    # ---------------------------------------------------------------- routes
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

    def outer_bearing(self, arm: str, entry: bool) -> float:
        """Bearing of an arm's outer end seen from the ring centre, degrees anticlockwise from east."""
        chain = self.entries[arm] if entry else self.exits[arm]
        end = self.lanelets[chain[0]].centerline[0] if entry else self.lanelets[chain[-1]].centerline[-1]
        return bearing(end - self.center)

    def opposite_roads(self, tolerance_deg: float = 30.0) -> list[Road]:
        """Roads across the roundabout: the routes from an entry approach to an exit approach about 180 degrees
        away (the lanes of one approach together, see :meth:`arm_lanes`; an approach's bearing is the circular
        mean of its arms' outer ends), both directions of one road together. Two directions are one road
        when each one's entry lies within the tolerance of the other's exit. Sorted by their smallest entry
        bearing (degrees anticlockwise from east)."""
        bearings = {}
        for entry, arms in ((True, self.entries), (False, self.exits)):
            for name, group in self.arm_lanes(arms).items():
                u = np.radians([self.outer_bearing(a, entry) for a in group])
                bearings[entry, name] = (bearing(np.array([np.cos(u).sum(), np.sin(u).sum()])), group)
        ins = {k[1]: v for k, v in bearings.items() if k[0]}
        outs = {k[1]: v for k, v in bearings.items() if not k[0]}
        directions = sorted(((e, x) for e in ins for x in outs
                             if angle_between(ins[e][0], outs[x][0]) >= 180 - tolerance_deg),
                            key=lambda d: (ins[d[0]][0], outs[d[1]][0]))
        road_of = list(range(len(directions)))   # union-find over the directions
        def find(k):
            while road_of[k] != k:
                k = road_of[k]
            return k
        for i, (e1, x1) in enumerate(directions):
            for j, (e2, x2) in enumerate(directions[:i]):
                if (angle_between(ins[e2][0], outs[x1][0]) <= tolerance_deg
                        and angle_between(outs[x2][0], ins[e1][0]) <= tolerance_deg):
                    road_of[find(i)] = find(j)
        roads = []
        for root in sorted({find(k) for k in range(len(directions))}):
            dirs = tuple(d for k, d in enumerate(directions) if find(k) == root)
            routes = tuple((a, b) for e, x in dirs for a in ins[e][1] for b in outs[x][1])
            opposition = float(np.mean([angle_between(ins[e][0], outs[x][0]) for e, x in dirs]))
            roads.append(Road(dirs, routes, opposition))
        return roads


@dataclass(frozen=True)
class Road:
    """A road across the roundabout: its directions (entry approach, exit approach), named after the
    approaches' first arms; the (entry arm, exit arm) routes they hold, every lane of the entry approach to
    every lane of the exit approach (some drivable only with lane changes, so not in ``RoadMap.routes``);
    and the mean angle in degrees between the entry and exit bearings of its directions (180: straight
    across)."""

    directions: tuple[tuple[str, str], ...]
    routes: tuple[tuple[str, str], ...]
    opposition_deg: float


def angle_between(a: float, b: float) -> float:
    """The angle in degrees between two bearings given in degrees (0..180)."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _ring_order(m: RoadMap):
    """Sort key of ring lanelets: the ring's own in driving order, then the lanes beside them (by id), so
    that on a one-lane ring the arms are found in the order they always were."""
    pos = {lid: k for k, lid in enumerate(m.ring)}
    return lambda lid: (pos.get(lid, len(pos)), lid)


def bearing(vec: np.ndarray) -> float:
    """Bearing of a direction in the map frame (x east, y north): degrees anticlockwise from east, 0..360."""
    return math.degrees(math.atan2(vec[1], vec[0])) % 360


def bearing_label(vec: np.ndarray) -> str:
    """Compass label (E, NE, N, ...) of a direction in the map frame (x east, y north)."""
    return COMPASS[int(((bearing(vec) + 22.5) % 360) // 45)]
