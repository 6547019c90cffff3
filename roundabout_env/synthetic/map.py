"""The synthetic roundabout as a Lanelet2 map, written like the INTERACTION maps (lat/lon around origin 0, 0)."""
from __future__ import annotations

import os
from pathlib import Path

import lanelet2
from lanelet2.core import (AttributeMap, Lanelet, LaneletMap, LineString3d, Point3d, RightOfWay,
                           SpeedLimit, TrafficSignsWithType)
from lanelet2.io import Origin
from lanelet2.projection import UtmProjector

from roundabout_env.synthetic.config import ARMS
from roundabout_env.synthetic.geometry import RoundaboutGeometry

LANELET_ID0, WAY_ID0, NODE_ID0, REGELEM_ID0 = 30000, 10000, 1000, 50000   # id ranges of the real maps
SPEED_LIMIT_SIGN = "25mph"                                                 # 11.18 m/s, as in SR and FT
LANELET_TAGS = {"type": "lanelet", "subtype": "road", "location": "urban", "one_way": "yes", "region": "us-ca"}


def projector() -> UtmProjector:
    """The projection of the INTERACTION maps: UTM with its origin at lat = lon = 0."""
    return UtmProjector(Origin(0.0, 0.0))


class _Ids:
    def __init__(self, start: int):
        self.next = start

    def __call__(self) -> int:
        self.next += 1
        return self.next - 1


def build_map(geometry: RoundaboutGeometry) -> tuple[LaneletMap, dict[str, int]]:
    """The Lanelet2 map of ``geometry`` and the lanelet id of every lanelet name.

    Lanelets connect only through shared end points: points are deduplicated to the
    millimetre, so the end line of one lanelet *is* the start line of its successor.
    """
    node_id, way_id, ll_id, re_id = _Ids(NODE_ID0), _Ids(WAY_ID0), _Ids(LANELET_ID0), _Ids(REGELEM_ID0)
    points: dict[tuple[int, int], Point3d] = {}

    def point(xy) -> Point3d:
        key = (round(float(xy[0]) * 1000), round(float(xy[1]) * 1000))
        if key not in points:
            points[key] = Point3d(node_id(), float(xy[0]), float(xy[1]), 0.0)
        return points[key]

    bounds: dict[tuple, LineString3d] = {}

    def bound(xy, kind) -> LineString3d:
        """One line string per line: the divider of two lanes side by side is the right bound of the left
        lanelet and the left bound of the right one, which is how Lanelet2 sees them as neighbours."""
        pts = [point(p) for p in xy]
        key = (tuple(p.id for p in pts), kind)
        if key not in bounds:
            attrs = {"type": kind[0]} | ({"subtype": kind[1]} if kind[1] else {})
            bounds[key] = LineString3d(way_id(), pts, AttributeMap(attrs))
        return bounds[key]

    speed = SpeedLimit(re_id(), AttributeMap({"sign_type": SPEED_LIMIT_SIGN}), TrafficSignsWithType([]))
    speed.attributes["subtype"] = "speed_limit"      # the constructor tags it as a generic traffic sign
    lanelets: dict[str, Lanelet] = {}
    for name, g in geometry.lanelets.items():
        ll = Lanelet(ll_id(), bound(g.left, g.left_type), bound(g.right, g.right_type), AttributeMap(LANELET_TAGS))
        ll.addRegulatoryElement(speed)
        lanelets[name] = ll
    # right of way: each entry's last lanelets yield to the ring lanelets entering its merge;
    # the reference line is the yield line (the start of the entry's last lanelets), as in SR
    for arm in ARMS:
        yielding = [ll for name, ll in lanelets.items() if geometry.lanelets[name].arm == arm
                    and geometry.lanelets[name].part == "entry_3"]
        priority = [ll for name, ll in lanelets.items() if geometry.lanelets[name].arm == arm
                    and geometry.lanelets[name].part == "ring_merge_in"]
        ref = LineString3d(way_id(), [yielding[0].leftBound[0], yielding[-1].rightBound[0]],
                           AttributeMap({"type": "virtual"}))
        row = RightOfWay(re_id(), AttributeMap({}), priority, yielding, ref)
        for ll in yielding + priority:
            ll.addRegulatoryElement(row)
    lmap = lanelet2.core.createMapFromLanelets(list(lanelets.values()))
    return lmap, {name: ll.id for name, ll in lanelets.items()}


def write_map(path: str | os.PathLike, geometry: RoundaboutGeometry) -> dict[str, int]:
    """Write the map of ``geometry`` to ``path`` (.osm); returns the lanelet ids by name."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lmap, ids = build_map(geometry)
    lanelet2.io.write(str(path), lmap, projector())
    return ids
