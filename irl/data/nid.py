"""The NID rule: free drives across the roundabout on its main road, chosen by approach, never by arm names.

:class:`NIDRules` holds the rule; :func:`nid_routes` picks the routes (the main road, or explicit ones) and
finds the free drives on them; ``irl.data.demonstrations.extract_nid`` makes them demonstrations.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from roundabout_env.geometry import project_to_polyline
from roundabout_env.roadmap import Road


@dataclass(frozen=True)
class NIDRules:
    """Non-interactive drives: free flow across the roundabout between opposite approaches.

    A drive is free when it covers its route's arms (see ``edge_margin``) and never drops below
    ``min_speed``; it is the part of a track from where it is on the route's first lanelet to where it is on
    its last (the recorded area may reach beyond the arms' chains, as in EP). A drive that changes lanes
    follows its own lanelets from the outer end of its entry lane to the outer end of its exit lane.

    ``routes``: the (entry arm, exit arm) pairs to keep. ``None`` (the default) means the main road: among
    the roads across the roundabout (routes between approaches about 180 degrees apart, within
    ``opposite_tolerance_deg``, lanes of one approach together, both directions together; see
    ``RoadMap.opposite_roads``) the one with the most free drives, ties broken by the most tracks on its
    routes, then by the straighter road (``Road.opposition_deg``), then by the order of ``opposite_roads``
    (the smallest entry bearing, anticlockwise from east). On SR this is the paper's west <-> east
    ("travelling across the roundabout horizontally"). Explicit routes must name an entry arm and an exit
    arm of the map.
    """

    routes: tuple[tuple[str, str], ...] | None = None
    min_speed: float = 4.5          # m/s at the reference speed limit: never drops below (never yields or queues)
    # scaled by the map's speed limit / reference_speed, so that it means the same share of the limit on a
    # slower roundabout; SR's, FT's and the synthetic one's limit is the reference (25 mph)
    reference_speed: float = 11.176  # m/s
    opposite_tolerance_deg: float = 30.0
    # a track covers an arm when it starts (ends) within this distance of where the recorded area
    # begins (ends) on the arm's outermost lanelet: the median first (last) position of all tracks there
    edge_margin: float = 10.0       # m

    def __post_init__(self):
        if self.routes is not None:
            try:
                if isinstance(self.routes, str) or any(isinstance(r, str) for r in self.routes):
                    raise TypeError("a route is a pair, not a string")
                routes = tuple((str(a), str(b)) for a, b in self.routes)
                if not routes:
                    raise ValueError("no routes")
            except (TypeError, ValueError):
                raise ValueError(f"NIDRules.routes must be (entry arm, exit arm) pairs or None, "
                                 f"got {self.routes!r}") from None
            object.__setattr__(self, "routes", routes)


@dataclass(frozen=True)
class RouteChoice:
    """The routes the NID rule keeps and why: ``rule`` is "main road" or "explicit"; ``candidates`` has one
    entry per road considered (its directions, routes, free drives, tracks on its routes, opposition)."""

    routes: tuple[tuple[str, str], ...]
    rule: str
    candidates: tuple[dict, ...]


def nid_routes(scenario, rules: NIDRules = NIDRules()) -> tuple[RouteChoice, list[tuple]]:
    """The routes the NID rule keeps (see :class:`NIDRules`) and the free drives on them, as
    (recording, track, route, frame slice, lanelets) in recording order. A drive's lanelets are its own
    from the outer entry lanelet to the outer exit lanelet (on a drive that keeps its lane: its route's)."""
    m = scenario.map
    if rules.routes is None:
        roads, rule = m.opposite_roads(rules.opposite_tolerance_deg), "main road"
    else:
        bad = [r for r in rules.routes if r[0] not in m.entries or r[1] not in m.exits]
        if bad:
            raise ValueError(f"NIDRules.routes: {bad} are not (entry arm, exit arm) pairs of map {m.path}; "
                             f"its entries are {sorted(m.entries)}, its exits {sorted(m.exits)}")
        roads, rule = [Road((), tuple(dict.fromkeys(rules.routes)), float("nan"))], "explicit"
    wanted = {r for road in roads for r in road.routes}
    edges = recorded_edges(scenario)
    outer = ({c[0] for c in m.entries.values()}, {c[-1] for c in m.exits.values()})
    min_speed = rules.min_speed * m.speed_limit / rules.reference_speed
    drives, tracks = [], Counter()
    for rec in scenario.files:
        for track, match in zip(rec.tracks, rec.matches):
            if match.route not in wanted:
                continue
            tracks[match.route] += 1
            # its own lanelets, outer end to outer end (the map's routes hold no lane-changing paths)
            lanes = _outer_to_outer(match.sequence, *outer)
            span = _free_span(m, track, match, lanes, edges, rules.edge_margin, min_speed) if lanes else None
            if span is not None:
                drives.append((rec, track, match.route, span, lanes))
    free = Counter(d[2] for d in drives)
    candidates = tuple({"directions": [f"{e}->{x}" for e, x in road.directions],
                        "routes": {f"{a}->{b}": free[a, b] for a, b in road.routes},
                        "free_drives": sum(free[r] for r in road.routes),
                        "tracks": sum(tracks[r] for r in road.routes),
                        "opposition_deg": road.opposition_deg} for road in roads)
    # max() keeps the first of equal keys: the order of opposite_roads
    best = max(range(len(roads)), key=lambda k: (candidates[k]["free_drives"], candidates[k]["tracks"],
                                                 roads[k].opposition_deg), default=None)
    chosen = roads[best].routes if best is not None else ()
    return RouteChoice(chosen, rule, candidates), [d for d in drives if d[2] in chosen]


def _outer_to_outer(sequence: tuple[int, ...], firsts: set[int], lasts: set[int]) -> tuple[int, ...]:
    """A track's own lanelets from the first outer entry lanelet to the last outer exit lanelet on it (the
    route of a drive that changes lanes, which the map's routes between arms do not hold); () without them."""
    i = next((k for k, lid in enumerate(sequence) if lid in firsts), None)
    j = next((k for k in range(len(sequence) - 1, -1, -1) if sequence[k] in lasts), None)
    return tuple(sequence[i:j + 1]) if i is not None and j is not None and i < j else ()


def _free_span(m, track, match, lanes: tuple[int, ...], edges: dict[int, float], margin: float,
               min_speed: float) -> slice | None:
    """The frames of a free drive along ``lanes`` (see :class:`NIDRules`), or None."""
    on_first, on_last = np.flatnonzero(match.lanelet == lanes[0]), np.flatnonzero(match.lanelet == lanes[-1])
    if not len(on_first) or not len(on_last) or on_first[0] >= on_last[-1]:
        return None
    span = slice(int(on_first[0]), int(on_last[-1]) + 1)
    if _covers(m, track.kin.xy[span], lanes, edges, margin) and track.kin.speed[span].min() >= min_speed:
        return span
    return None


def recorded_edges(scenario) -> dict[int, float]:
    """Where the recorded area begins on each entry's outer lanelet and ends on each exit's outer lanelet.

    Arc length along the lanelet's centreline: the median first (last) position of the tracks that
    start (end) there. Learnt from the data, so that it holds on any map and recording.
    """
    m = scenario.map
    firsts = {m.entries[a][0]: [] for a in m.entries}
    lasts = {m.exits[a][-1]: [] for a in m.exits}
    for rec in scenario.files:
        for t, mt in zip(rec.tracks, rec.matches):
            if mt.sequence[0] in firsts:
                firsts[mt.sequence[0]].append(t.kin.xy[0])
            if mt.sequence[-1] in lasts:
                lasts[mt.sequence[-1]].append(t.kin.xy[-1])
    edges = {}
    for table in (firsts, lasts):
        for lid, pts in table.items():
            if pts:
                edges[lid] = float(np.median(project_to_polyline(np.array(pts), m.lanelets[lid].centerline)[1]))
    return edges


def _covers(m, xy: np.ndarray, lanes: tuple[int, ...], edges: dict[int, float], margin: float) -> bool:
    """The drive ``xy`` along ``lanes`` starts (ends) within ``margin`` of where the recorded area begins
    (ends) on its first (last) lanelet."""
    first, last = lanes[0], lanes[-1]
    s0 = project_to_polyline(xy[:1], m.lanelets[first].centerline)[1][0]
    s1 = project_to_polyline(xy[-1:], m.lanelets[last].centerline)[1][0]
    return s0 <= edges.get(first, np.inf) + margin and s1 >= edges.get(last, -np.inf) - margin
