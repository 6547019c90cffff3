"""Ground-truth counts of the demonstrations the project extracts, from the generator's own routes.

They use the same rules as the extraction (NID: W<->E drives that never drop below a speed;
ID: an entrant and a ring vehicle near a merge point together, arriving close in time), so
tests can check that a recording holds enough of each without map matching.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roundabout_env.synthetic.config import ARMS
from roundabout_env.synthetic.geometry import lanelet_name
from roundabout_env.synthetic.traffic import Simulation


@dataclass(frozen=True)
class InteractionPair:
    merge_arm: str
    ego: int              # vehicle index (entering at merge_arm)
    other: int            # vehicle index (in the ring)
    ego_arrival: float    # s, time at the merge point
    other_arrival: float
    window: float         # s both within (0, max_distance] of the merge point


def nid_vehicles(sim: Simulation, min_speed: float = 4.5) -> list[int]:
    """W->E and E->W vehicles driven end to end whose speed never drops below ``min_speed``."""
    out = []
    for v, r in enumerate(sim.drivers.route):
        route = sim.routes.routes[r]
        if {route.entry, route.exit} != {"W", "E"} or sim.first_frame[v] < 0:
            continue
        if not sim.finished[v] or len(sim.s[v]) < 2:     # still on the map when the recording ends
            continue
        speed = np.diff(sim.s[v]) / sim.dt
        if speed.min() >= min_speed:
            out.append(v)
    return out


def _arrival(t: np.ndarray, dist: np.ndarray) -> float:
    k = np.flatnonzero(dist <= 0)
    return float(t[k[0]]) if len(k) else np.nan


def interaction_pairs(sim: Simulation, max_distance: float = 20.0, min_window: float = 2.0,
                      max_arrival_gap: float = 2.0) -> list[InteractionPair]:
    """Entrant / ring-vehicle pairs at each merge point (of every ring lane) that satisfy the ID rules."""
    R, g = sim.routes.routes, sim.routes.geometry
    pairs = []
    for arm, lane in ((arm, lane) for arm in ARMS for lane in range(g.config.ring_lanes)):
        merge = lanelet_name(arm, "ring_merge", lane)
        ego, ring = [], []
        for v, r in enumerate(sim.drivers.route):
            names = R[r].lanelets
            if merge not in names or sim.first_frame[v] < 0:
                continue
            k = names.index(merge)
            t = (sim.first_frame[v] + np.arange(len(sim.s[v]))) * sim.dt
            dist = R[r].starts[k] - sim.s[v]
            (ego if g.lanelets[names[k - 1]].part == "entry_3" else ring).append((v, t, dist))
        for e, te, de in ego:
            for o, to, do in ring:
                lo, hi = max(te[0], to[0]), min(te[-1], to[-1])
                if hi - lo < min_window:
                    continue
                fe = np.round((np.arange(lo, hi + 1e-9, sim.dt) - te[0]) / sim.dt).astype(int)
                fo = np.round((np.arange(lo, hi + 1e-9, sim.dt) - to[0]) / sim.dt).astype(int)
                both = (de[fe] > 0) & (de[fe] <= max_distance) & (do[fo] > 0) & (do[fo] <= max_distance)
                window = both.sum() * sim.dt
                ae, ao = _arrival(te, de), _arrival(to, do)
                if window >= min_window - 1e-9 and abs(ae - ao) <= max_arrival_gap:
                    pairs.append(InteractionPair(arm, e, o, ae, ao, window))
    return pairs


# A detected change counts as the generator's when it is the same vehicle, the same pair of lanelets and
# within this many frames of the divider crossing. A change spans a whole lanelet (12 m or more, over 1 s
# at the speed limit), and the matcher switches where the two lanes' emission costs cross, at the divider:
# a second either side stays inside the manoeuvre, while a vehicle changes lanes at most once per lanelet.
FRAME_TOLERANCE = 10


@dataclass(frozen=True)
class LaneChange:
    track_id: int
    frame: int            # frame id at which it crosses the divider
    from_lanelet: str     # lanelet names (``write_map`` returns their ids)
    to_lanelet: str


def lane_changes(sim: Simulation) -> list[LaneChange]:
    """Every lane change the generator made, by track id of the written track file."""
    return [LaneChange(tid, frame, a, b) for v, tid in sim.track_ids().items() for frame, a, b in sim.lane_changes(v)]


def lane_change_scores(found: list[tuple[int, int, int, int]], true: list[tuple[int, int, int, int]],
                       tolerance: int) -> dict:
    """Precision and recall of detected lane changes against the truth, both as (track id, frame id, from
    lanelet id, to lanelet id): detections and true changes are paired one to one, nearest frames first,
    among those with the same track and lanelet pair within ``tolerance`` frames (so a detection that flickers
    back and forth cannot count twice); ``frame_errors``: |frame difference| of each pair."""
    pairs = sorted((abs(x[1] - y[1]), i, j) for i, x in enumerate(found) for j, y in enumerate(true)
                   if x[0] == y[0] and x[2:] == y[2:] and abs(x[1] - y[1]) <= tolerance)
    used_found, used_true, right = set(), set(), []
    for err, i, j in pairs:
        if i not in used_found and j not in used_true:
            used_found.add(i), used_true.add(j), right.append(err)
    return {"found": len(found), "true": len(true), "precision": len(right) / len(found) if found else 1.0,
            "recall": len(right) / len(true) if true else 1.0, "frame_errors": right}
