"""Lane changes of IDM-driven agents: the path from where an agent is onto a lane beside it.

highway-env's IDMVehicle decides lane changes with MOBIL and then steers towards the target lane; an agent
here drives along a path (its recorded route), so a change replaces the rest of the path: a quintic blend
(:func:`~roundabout_env.lanelets.blend_centrelines`) from the old path onto the target lane's centreline,
then that lane and its successors, at each junction the one that stays nearest the old path (the agent
keeps its route, one lane over), for as long as the old path went on.
"""
from __future__ import annotations

import numpy as np

from roundabout_env.reference import ReferencePath, arc_length, resample_polyline
from roundabout_env.lanelets import blend_centrelines


def _cut(xy: np.ndarray, start: float, stop: float = np.inf) -> np.ndarray:
    """The part of a polyline between two arc lengths (interpolated ends)."""
    s = arc_length(xy)
    stop = min(stop, s[-1])
    inner = (s > start) & (s < stop)
    ends = [np.c_[np.interp(v, s, xy[:, 0]), np.interp(v, s, xy[:, 1])] for v in (start, stop)]
    return np.concatenate([ends[0], xy[inner], ends[1]])


AGENT_ROOM = 2.0   # m each side of an agent's path: it only steers along it, the room is never sampled


def follow_successors(road_map, lid: int, total: float, need: float, choose) -> list[np.ndarray]:
    """The centrelines (each without its first point) of the lanelets after ``lid``, one successor at a time
    (``choose(successors)`` picks it), until ``total`` plus their lengths reaches ``need`` or the map ends."""
    parts = []
    while total < need:
        succ = [x for x in road_map.lanelets[lid].successors if x in road_map.lanelets]
        if not succ:
            break
        lid = choose(succ)
        c = np.asarray(road_map.lanelets[lid].centerline, float)
        parts.append(c[1:])
        total += float(arc_length(c)[-1])
    return parts


def agent_path(network, xy: np.ndarray) -> tuple[ReferencePath, np.ndarray]:
    """(path, lane index per station) of an agent along the polyline ``xy``, resampled every metre."""
    xy = xy[np.r_[True, np.hypot(*np.diff(xy, axis=0).T) > 1e-3]]
    ref_xy = resample_polyline(xy, 1.0)
    ref = ReferencePath(ref_xy, np.full(len(ref_xy), AGENT_ROOM), np.full(len(ref_xy), AGENT_ROOM))
    return ref, network.closest_lanes(ref.xy, ref.heading)


def changed_path(road_map, network, path: ReferencePath, s: float, target, change_length: float
                 ) -> tuple[ReferencePath, np.ndarray]:
    """(path, lane index per station) from arc length ``s`` of ``path`` onto lane ``target`` of the network."""
    lane = network.get_lane(target)
    here, _ = path.point(s)
    remaining = max(path.length - s, change_length + 1.0)
    first = _cut(lane.xy, max(lane.local_coordinates(here)[0], 0.0))

    def nearest_the_old_path(succ):
        ends = np.array([road_map.lanelets[x].centerline[-1] for x in succ])
        return succ[int(np.abs(path.project(ends)[1]).argmin())]

    target_xy = np.concatenate([first] + follow_successors(road_map, lane.lanelet_id, float(arc_length(first)[-1]),
                                                           remaining, nearest_the_old_path))
    length = min(change_length, float(arc_length(target_xy)[-1]), path.length - s)
    if length > 1.0:
        blend = blend_centrelines(_cut(path.xy, s, s + length), _cut(target_xy, 0.0, length))
        target_xy = np.concatenate([blend, _cut(target_xy, length)[1:]])
    return agent_path(network, target_xy)
