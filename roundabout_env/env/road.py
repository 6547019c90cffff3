"""highway-env road network built from a RoadMap's routing graph, with vectorised lane lookups.

Every lanelet's centreline becomes one ``PolyLaneFixedWidth`` lane between two
nodes of the routing graph: a node is a junction where a lanelet ends and its
successors start, so lanelets with a common successor end in the same node
(union-find over lanelet ends and starts). Side neighbours (lanes beside each
other driving the same way) start and end in the same nodes, so they are lanes of
one edge, ordered from left to right: highway-env's ``side_lanes`` and lane changes
(MOBIL for IDM agents) see them, and a replayed agent that changes lanes keeps a
lane of its road. highway-env's own lookups are
Python loops (``get_closest_lane_index`` scans every lane and every curve
pose), so this module replaces them with numpy over all centreline segments.
"""
from __future__ import annotations

import numpy as np
import shapely
from highway_env.road.lane import LineType, PolyLaneFixedWidth
from highway_env.road.road import LaneIndex, RoadNetwork

from roundabout_env.kernels import closest_segments
from roundabout_env.reference import arc_length


class MapLane(PolyLaneFixedWidth):
    """A lanelet centreline: highway-env's polyline lane with vectorised Frenet projection.

    ``width_at`` follows the lanelet bounds (measured at the centreline points)
    instead of one fixed width, as highway-env's ``PolyLane`` does, but precomputed.
    """

    MIN_SPLINE = 1.0  # m: highway-env's curve_sample_distance

    def __init__(self, lanelet_id: int, centerline: np.ndarray, widths: np.ndarray,
                 speed_limit: float, line_types=None):
        xy = np.asarray(centerline, float)
        s = arc_length(xy)
        spline = xy.copy()
        if s[-1] < self.MIN_SPLINE:  # highway-env's spline samples every metre and refuses shorter curves
            end = spline[-1] - spline[-2]
            spline[-1] = spline[-2] + end * (np.hypot(*end) + self.MIN_SPLINE - s[-1]) / np.hypot(*end)
        super().__init__([tuple(p) for p in spline], width=float(np.mean(widths)),
                         line_types=line_types or (LineType.NONE, LineType.NONE), speed_limit=speed_limit)
        self.lanelet_id = lanelet_id
        self.xy = xy
        self.s = s
        self.length = float(s[-1])
        seg = np.diff(self.xy, axis=0)
        self._seg = seg
        self._seg_len2 = np.maximum((seg ** 2).sum(1), 1e-12)
        self._seg_heading = np.arctan2(seg[:, 1], seg[:, 0])
        self._widths = np.asarray(widths, float)

    def local_coordinates(self, position: np.ndarray) -> tuple[float, float]:
        p = np.asarray(position, float)
        a = self.xy[:-1]
        u = np.clip(((p - a) * self._seg).sum(1) / self._seg_len2, 0.0, 1.0)
        d2 = ((a + u[:, None] * self._seg - p) ** 2).sum(1)
        j = int(d2.argmin())
        t = self._seg[j] / np.sqrt(self._seg_len2[j])
        r = p - self.xy[j]
        lon = self.s[j] + float(r @ t)
        lat = float(t[0] * r[1] - t[1] * r[0])
        # beyond the ends the polyline is extended straight, as highway-env's spline does
        if j == 0 and lon < 0 or j == len(self._seg) - 1 and lon > self.length:
            return lon, lat
        return min(max(lon, self.s[j]), self.s[j + 1]), lat

    def heading_at(self, longitudinal: float) -> float:
        j = int(np.clip(np.searchsorted(self.s, longitudinal, side="right") - 1, 0, len(self._seg) - 1))
        return float(self._seg_heading[j])

    def position(self, longitudinal: float, lateral: float) -> np.ndarray:
        j = int(np.clip(np.searchsorted(self.s, longitudinal, side="right") - 1, 0, len(self._seg) - 1))
        h = self._seg_heading[j]
        c, s = np.cos(h), np.sin(h)
        base = self.xy[j] + (longitudinal - self.s[j]) * np.array([c, s])
        return base + lateral * np.array([-s, c])

    def width_at(self, longitudinal: float) -> float:
        return float(np.interp(longitudinal, self.s, self._widths))


def _union_find_nodes(lanelets: dict) -> tuple[dict[int, str], dict[int, str]]:
    """(start node, end node) names per lanelet id from the successor relation."""
    parent: dict = {}

    def find(x):
        parent.setdefault(x, x)
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    def union(a, b):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)

    for lid, lane in lanelets.items():
        find(("start", lid))
        find(("end", lid))
        for succ in lane.successors:
            if succ in lanelets:
                union(("end", lid), ("start", succ))
        for side in getattr(lane, "neighbours", ()):  # a minimal map may give successors only
            if side in lanelets:
                union(("start", lid), ("start", side))
                union(("end", lid), ("end", side))
    names: dict = {}
    start, end = {}, {}
    for lid in sorted(lanelets):
        for kind, out in (("start", start), ("end", end)):
            root = find((kind, lid))
            out[lid] = names.setdefault(root, f"n{len(names)}")
    return start, end


OPEN_END = 10.0   # m the drivable area continues beyond a lanelet end no other lanelet continues (> a car)


class MapRoadNetwork(RoadNetwork):
    """A RoadNetwork of MapLanes with a vectorised closest-lane lookup and a drivable-area test."""

    HEADING_WEIGHT = 1.0  # m per rad, as highway-env's distance_with_heading

    def __init__(self, road_map, speed_limit: float | None = None):
        super().__init__()
        self.road_map = road_map
        limit = float(speed_limit if speed_limit is not None else road_map.speed_limit)
        self.start_node, self.end_node = _union_find_nodes(road_map.lanelets)
        self.index_of: dict[int, LaneIndex] = {}
        seg_a, seg_b, seg_lane = [], [], []
        self.lane_indices: list[LaneIndex] = []
        polygons = []
        for lid in _left_to_right(road_map):
            ll = road_map.lanelets[lid]
            c = np.asarray(ll.centerline, float)
            widths = _widths(c, np.asarray(ll.left, float), np.asarray(ll.right, float))
            lane = MapLane(lid, c, widths, limit, (LineType.CONTINUOUS, LineType.CONTINUOUS))
            _from, _to = self.start_node[lid], self.end_node[lid]
            self.add_lane(_from, _to, lane)
            index = (_from, _to, len(self.graph[_from][_to]) - 1)
            self.index_of[lid] = index
            k = len(self.lane_indices)
            self.lane_indices.append(index)
            seg_a.append(c[:-1])
            seg_b.append(c[1:])
            seg_lane.append(np.full(len(c) - 1, k))
            polygons.append(shapely.Polygon(np.r_[np.asarray(ll.left), np.asarray(ll.right)[::-1]]).buffer(0))
        self._a = np.concatenate(seg_a)
        self._ab = np.concatenate(seg_b) - self._a
        self._len2 = np.maximum((self._ab ** 2).sum(1), 1e-12)
        self._heading = np.arctan2(self._ab[:, 1], self._ab[:, 0])
        self._seg_lane = np.concatenate(seg_lane)
        polygons += _open_ends(road_map, shapely.union_all(polygons))
        self.area = shapely.union_all(polygons).buffer(0.01)  # closes slivers between adjacent lanelets
        shapely.prepare(self.area)
        self._buffered: dict[float, object] = {}

    def lane_of(self, lanelet_id: int):
        return self.get_lane(self.index_of[lanelet_id])

    def closest_lanes(self, xy: np.ndarray, heading: np.ndarray | None = None) -> np.ndarray:
        """Index into ``lane_indices`` of the closest lane for each of (P, 2) points (heading-aware)."""
        return self._seg_lane[self._closest_segments(xy, heading)]

    def lane_headings_near(self, xy: np.ndarray, tolerance: float) -> np.ndarray:
        """Driving directions [rad] of the centreline segments within ``tolerance`` of the closest one to a
        point (2,): every lane the point may be on where lanelets merge, split or overlap."""
        q = np.asarray(xy, float).reshape(1, 2)
        u = np.clip(((q - self._a) * self._ab).sum(-1) / self._len2, 0.0, 1.0)
        d = np.sqrt(((self._a + u[:, None] * self._ab - q) ** 2).sum(-1))
        return self._heading[d <= d.min() + tolerance]

    def _closest_segments(self, xy: np.ndarray, heading: np.ndarray | None) -> np.ndarray:
        p = np.ascontiguousarray(np.asarray(xy, float).reshape(-1, 2))
        h = np.empty(0) if heading is None else np.ascontiguousarray(np.asarray(heading, float).reshape(-1))
        return closest_segments(p, self._a, self._ab, self._len2, self._heading, h, float(self.HEADING_WEIGHT))

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None) -> LaneIndex:
        return self.lane_indices[int(self.closest_lanes(position, None if heading is None else [heading])[0])]

    def on_road(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points (..., 2) lie within ``margin`` of the drivable area (the union of lanelets)."""
        area = self.area
        if margin > 0:
            if margin not in self._buffered:
                self._buffered[margin] = self.area.buffer(margin)
                shapely.prepare(self._buffered[margin])
            area = self._buffered[margin]
        p = np.asarray(xy, float)
        return shapely.contains_xy(area, p[..., 0], p[..., 1])


def _open_ends(road_map, area) -> list:
    """The road beyond the map's open ends: a lanelet end that no other lanelet continues is where the mapped
    (recorded) area stops, not where the road does, so the drivable area goes on ``OPEN_END`` m along the
    lanelet's direction there (a car whose centre has just left the map's last lanelet is not off the road)."""
    shapely.prepare(area)
    out = []
    for ll in road_map.lanelets.values():
        c, left, right = (np.asarray(a, float) for a in (ll.centerline, ll.left, ll.right))
        for end, inner, l_pt, r_pt in ((c[-1], c[-2], left[-1], right[-1]), (c[0], c[1], left[0], right[0])):
            out_dir = (end - inner) / max(float(np.hypot(*(end - inner))), 1e-9)
            if shapely.contains_xy(area, *(end + 0.5 * out_dir)):
                continue   # another lanelet continues the road here
            out.append(shapely.Polygon([l_pt, r_pt, r_pt + OPEN_END * out_dir, l_pt + OPEN_END * out_dir]).buffer(0))
    return out


def _left_to_right(road_map) -> list[int]:
    """Lanelet ids by id, except that side neighbours follow each other from the leftmost to the rightmost."""
    out, seen = [], set()
    for lid in sorted(road_map.lanelets):
        if lid in seen:
            continue
        lane = road_map.lanelets[lid]
        if getattr(lane, "neighbours", ()):
            left, right = road_map.side_neighbours(lid)
            group = [*reversed(left), lid, *right]
        else:
            group = [lid]
        out += [g for g in group if g not in seen]
        seen.update(group)
    return out


def _widths(c: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Distance between the bounds at each centreline point."""
    def dist(p, line):
        a, ab = line[:-1], np.diff(line, axis=0)
        u = np.clip(((p[:, None] - a) * ab).sum(-1) / np.maximum((ab ** 2).sum(-1), 1e-12), 0, 1)
        return np.sqrt(((a + u[..., None] * ab - p[:, None]) ** 2).sum(-1)).min(1)
    return dist(c, left) + dist(c, right)
