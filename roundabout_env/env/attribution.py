"""Who is at fault when the ego touches another vehicle: nuPlan's at-fault rules adapted to a roundabout
(docs/traffic.md, "Collision attribution", states them; this module is their one implementation), and the
contacts among all vehicles of a frame as arrays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roundabout_env.geometry import rectangles_overlap

STOPPED_SPEED = 0.1          # m/s: nuPlan's stopped-ego threshold, on the 10 Hz recordings' speed noise
AHEAD_CONE = np.pi / 4       # rad either side of a vehicle's heading that is "ahead of it"

AT_FAULT = {"front": True, "stopped_track": True, "entering_without_priority": True, "lateral_out_of_lane": True,
            "stopped_ego": False, "rear": False, "hit_by_entering": False, "lateral": False}


@dataclass(frozen=True)
class Party:
    """One vehicle of a contact: its state and where it is on the map."""

    xy: np.ndarray
    heading: float
    speed: float
    length: float
    circulating: bool   # its centre is on a ring lanelet, driving the ring's way
    in_lane: bool       # within one lane (not straddling two, not off the road)


def _ahead(of: Party, other: Party) -> bool:
    """``other`` lies ahead of ``of``: beyond its front axle line, within the cone around its heading."""
    d = np.asarray(other.xy, float) - np.asarray(of.xy, float)
    u = np.array([np.cos(of.heading), np.sin(of.heading)])
    lon = float(d @ u)
    bearing = abs((np.arctan2(d[1], d[0]) - of.heading + np.pi) % (2 * np.pi) - np.pi)
    return lon > of.length / 4 and bearing <= AHEAD_CONE


def classify(ego: Party, other: Party) -> str:
    """The kind of an ego contact (a key of ``AT_FAULT``), by the rules in docs/traffic.md in their order."""
    if ego.speed < STOPPED_SPEED:
        return "stopped_ego"
    ego_ahead, other_ahead = _ahead(other, ego), _ahead(ego, other)
    if ego_ahead and not other_ahead:
        return "rear"
    if other_ahead and not ego_ahead:
        return "stopped_track" if other.speed < STOPPED_SPEED else "front"
    if ego.circulating != other.circulating:
        return "hit_by_entering" if ego.circulating else "entering_without_priority"
    return "lateral" if ego.in_lane else "lateral_out_of_lane"


def party(network, ring_lanelets, xy, heading: float, speed: float, length: float, width: float) -> Party:
    """A vehicle's Party from the road network: its nearest lane (position and heading) decides whether it
    circulates and whether it keeps within that lane."""
    k = int(network.closest_lanes(np.asarray(xy, float)[None], [heading])[0])
    lane = network.get_lane(network.lane_indices[k])
    lon, lat = lane.local_coordinates(np.asarray(xy, float))
    dh = abs((heading - lane.heading_at(lon) + np.pi) % (2 * np.pi) - np.pi)
    circulating = lane.lanelet_id in ring_lanelets and dh <= np.pi / 3
    in_lane = abs(lat) <= max(lane.width_at(lon) - width, 0.0) / 2 + 0.25
    return Party(np.asarray(xy, float), float(heading), float(speed), float(length), bool(circulating), bool(in_lane))


def overlapping_pairs(xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """(P, 2) index pairs i < j of the vehicles whose footprints overlap (circumcircle prefilter, then
    separating axes on the candidate pairs only)."""
    if len(xy) < 2:
        return np.zeros((0, 2), int)
    r = np.hypot(length, width) / 2
    dist = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
    i, j = np.nonzero(np.triu(dist <= r[:, None] + r[None], 1))
    if len(i) == 0:
        return np.zeros((0, 2), int)
    # rectangles_overlap broadcasts pair by pair: every candidate pair in one call
    hit = rectangles_overlap(xy[i], heading[i], length[i], width[i], xy[j], heading[j], length[j], width[j])
    return np.stack([i[hit], j[hit]], 1)
