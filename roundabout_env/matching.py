"""Map matching: each track's lanelet per frame by an HMM / Viterbi over lanelets.

Candidates are the lanelets within ``radius`` of a position (an STRtree query over
all positions of a file at once). The emission cost favours a small lateral offset
from the lanelet's centreline and agreement of the driving direction with the
lanelet's heading; the transition cost favours staying, then stepping to a
successor (or over one short successor), then changing lanes to a side neighbour
(cheaper where the routing graph allows the change than across a solid line; also
diagonally, onto a neighbour's successor or a successor's neighbour), and charges a
large penalty for any other jump, which is how tracks that leave the graph (cutting
across an island, say) are found; a track with a position farther than
``off_map_distance`` from every lanelet is off the map and does not follow the graph
either, unless it is only before the first lanelet of an open end of the map or past
the last one (where the recorded area reaches beyond the map). The Viterbi recursion runs for all tracks of a file at once, with the best
predecessor as a gather over one padded table of (predecessor, step cost).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roundabout_env.geometry import project_to_polyline
from roundabout_env.kernels import viterbi_paths
from roundabout_env.roadmap import RoadMap
from roundabout_env.tracks import Track


@dataclass(frozen=True)
class MatchConfig:
    radius: float = 1.0            # m: lanelets whose area lies within this distance are candidates
    sigma_lateral: float = 1.5     # m
    sigma_heading: float = 0.2     # rad
    min_speed_heading: float = 1.0  # m/s: below this the heading says nothing
    cost_successor: float = 2.0
    cost_skip: float = 6.0         # stepping over one lanelet (short lanelets at 10 Hz)
    cost_lane_change: float = 5.0  # to a side neighbour the routing graph allows changing into
    cost_solid_change: float = 10.0  # to a side neighbour across a bound the graph does not let one cross
    # a step the routing graph lacks but the map's geometry holds: across a shared bound to the oncoming lane
    # beside, or onto a lanelet overlapping this one the same way
    cost_geometric: float = 20.0
    cost_jump: float = 40.0        # any step the map does not contain
    parked_speed: float = 0.5      # m/s: a track that never exceeds this is parked
    off_map_distance: float = 5.0  # m: a position farther than this from every lanelet is off the map
    # rad: a moving vehicle heading farther than this from a lanelet's direction is crossing it or driving
    # against it, not driving on it, so the lanelet is no candidate there (a frame with none carries no information)
    max_heading_deviation: float = np.pi / 2


VERSION = 5  # bump when the matcher changes, so that caches are rebuilt
_FAR = 1e4   # emission cost of a lanelet that is not a candidate


@dataclass(frozen=True, eq=False)
class Match:
    """The map-matched route of one track."""

    track_id: int
    lanelet: np.ndarray          # (T,) lanelet id per frame
    sequence: tuple[int, ...]    # lanelets in driving order (consecutive repeats removed)
    follows_graph: bool          # every step is a successor step, a lane change or a geometric step
    entry: str | None            # entry arm the track starts on (None: started in the ring or elsewhere)
    exit: str | None             # exit arm it ends on
    starts_outer: bool           # first lanelet is the outermost lanelet of its entry arm
    ends_outer: bool             # last lanelet is the outermost lanelet of its exit arm
    parked: bool
    # (frame index, from lanelet, to lanelet) of every change to a side neighbour, in driving order
    lane_changes: tuple[tuple[int, int, int], ...] = ()
    # why it does not follow the graph: "off_map" or "wrong_way" (see MapMatcher.off_map), or
    # "no_connection" (a step the map does not contain)
    off_graph_reason: str | None = None
    jumps: tuple[tuple[int, int], ...] = ()   # the steps the map does not contain
    # steps the routing graph lacks but the map's geometry holds, as (from, to, reason): "oncoming" across a
    # shared bound to the lane beside that drives the other way, "overlapping" onto a lanelet drawn over this one
    geometric: tuple[tuple[int, int, str], ...] = ()

    @property
    def route(self) -> tuple[str, str] | None:
        return (self.entry, self.exit) if self.entry and self.exit and self.follows_graph else None


class MapMatcher:
    def __init__(self, roadmap: RoadMap, config: MatchConfig = MatchConfig()):
        import shapely
        self.map = roadmap
        self.config = config
        self.ids = np.array(list(roadmap.lanelets), dtype=np.int64)
        self.index = {int(lid): k for k, lid in enumerate(self.ids)}
        lanes = [roadmap.lanelets[int(i)] for i in self.ids]
        self._polys = shapely.buffer(shapely.polygons([shapely.linearrings(l.polygon) for l in lanes]),
                                     config.radius)
        shapely.prepare(self._polys)
        self._bounds = shapely.bounds(self._polys)
        area = shapely.polygons([shapely.linearrings(l.polygon) for l in lanes])
        self._area = shapely.STRtree(area)
        # where a vehicle matched to a lanelet may be: on it or on a lane beside it, either way
        self._beside = np.array([shapely.union_all(area[[k] + [self.index[n] for n in l.neighbours + l.oncoming]])
                                 for k, l in enumerate(lanes)])
        shapely.prepare(self._beside)
        self._pred, self._step_cost = _transitions(roadmap, self.index, config)

    def emissions(self, xy: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """(P, L) emission costs for positions and velocities of P frames."""
        c = self.config
        cost = np.full((len(xy), len(self.ids)), _FAR)
        pt_idx, ll_idx = self.candidates(xy)
        speed = np.hypot(vel[:, 0], vel[:, 1])
        heading = np.arctan2(vel[:, 1], vel[:, 0])
        for k in np.unique(ll_idx):
            pts = pt_idx[ll_idx == k]
            line = self.map.lanelets[int(self.ids[k])].centerline
            dist, _, seg, _ = project_to_polyline(xy[pts], line)
            seg_dir = line[seg + 1] - line[seg]
            dh = np.angle(np.exp(1j * (heading[pts] - np.arctan2(seg_dir[:, 1], seg_dir[:, 0]))))
            moving = speed[pts] > c.min_speed_heading
            along = ~moving | (np.abs(dh) <= c.max_heading_deviation)
            cost[pts[along], k] = (0.5 * (dist / c.sigma_lateral) ** 2 + moving * 0.5 * (dh / c.sigma_heading) ** 2)[along]
        return cost

    def candidates(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position index, lanelet index) of every position within ``radius`` of a lanelet's area, by lanelet
        (a bounding-box filter, then the prepared area's point test: far fewer tests than one per pair)."""
        import shapely
        found = []
        for k, (x0, y0, x1, y1) in enumerate(self._bounds):
            box = np.flatnonzero((xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1))
            found.append(box[shapely.intersects_xy(self._polys[k], xy[box, 0], xy[box, 1])])
        return np.concatenate(found), np.repeat(np.arange(len(found)), [len(f) for f in found])

    def match(self, tracks: list[Track], chunk: int = 32) -> list[Match]:
        """Match all tracks (of one file) at once, in chunks of similar length."""
        if not tracks:
            return []
        lengths = np.array([len(t) for t in tracks])
        xy = np.concatenate([t.kin.xy for t in tracks])
        vel = np.concatenate([t.kin.vel for t in tracks])
        em = self.emissions(xy, vel)
        em[(em >= _FAR).all(1)] = 0.0  # frames with no candidate at all carry no information
        starts = np.r_[0, np.cumsum(lengths)[:-1]]
        order = np.argsort(lengths, kind="stable")
        out: list[Match | None] = [None] * len(tracks)
        for lo in range(0, len(order), chunk):
            group = order[lo:lo + chunk]
            paths = self._viterbi([em[starts[b]:starts[b] + lengths[b]] for b in group])
            for b, path in zip(group, paths):
                out[b] = self.ids[path]
        return self.results(tracks, out)  # type: ignore[arg-type]

    def off_map(self, tracks: list[Track], lanelets: list[np.ndarray]) -> list[str | None]:
        """Per track, how it leaves the map's lanes, given its lanelet per frame (None: it does not).

        ``off_map``: no position within ``off_map_distance`` of a lanelet, or one farther than that from every
        lanelet other than behind the start of the track's first lanelet where that is an open end of the map
        (no predecessors), or past the end of its last lanelet where that is one (no successors): the recorded
        area may reach beyond the map's open ends, and a vehicle coming from there enters through them (not
        beside them).
        ``wrong_way``: a position on a lanelet but farther than that from the one it is matched to and the
        lanes beside that one (either way): the vehicle drives on lanes it cannot be matched to, against them.
        """
        import shapely
        if not tracks:
            return []
        xy = np.concatenate([t.xy for t in tracks])
        where = np.concatenate(lanelets)
        pt_idx, ll_idx = self.candidates(xy)
        on = np.zeros(len(xy), bool)
        on[pt_idx] = True
        # a position within radius of a lanelet is within off_map_distance of it (and of its matched lanelet,
        # where that is one of its candidates): only the others need the distance test
        short = self.config.radius <= self.config.off_map_distance
        far = ~on if short else np.ones(len(xy), bool)
        rest = np.flatnonzero(far)
        far[rest[self._area.query(_points(xy[rest]), predicate="dwithin", distance=self.config.off_map_distance)[0]]] = False
        unsure = on.copy()
        if short:
            unsure[pt_idx[self.ids[ll_idx] == where[pt_idx]]] = False
        astray = np.zeros(len(xy), bool)
        for lid in np.unique(where[unsure]):
            sel = np.flatnonzero(unsure & (where == lid))
            astray[sel] = ~shapely.dwithin(self._beside[self.index[int(lid)]], _points(xy[sel]), self.config.off_map_distance)
        out: list[str | None] = []
        cuts = np.cumsum([len(t) for t in tracks])[:-1]
        for t, ll, bad, wrong in zip(tracks, lanelets, np.split(far, cuts), np.split(astray, cuts)):
            first, last = self.map.lanelets[int(ll[0])], self.map.lanelets[int(ll[-1])]
            c0, c1 = first.centerline, last.centerline
            before = (ll == ll[0]) & (not first.predecessors) & ((t.xy - c0[0]) @ (c0[1] - c0[0]) < 0)
            after = (ll == ll[-1]) & (not last.successors) & ((t.xy - c1[-1]) @ (c1[-1] - c1[-2]) > 0)
            if bad.all() or (bad & ~before & ~after).any():
                out.append("off_map")
            else:
                out.append("wrong_way" if wrong.any() else None)
        return out

    def results(self, tracks: list[Track], lanelets: list[np.ndarray]) -> list[Match]:
        """The matches of ``tracks`` given their lanelet per frame (from :meth:`match` or a cache)."""
        return [self._result(t, ll, off) for t, ll, off in zip(tracks, lanelets, self.off_map(tracks, lanelets))]

    def _viterbi(self, emissions: list[np.ndarray]) -> list[np.ndarray]:
        lengths = np.array([len(e) for e in emissions])
        B, T, L = len(emissions), int(lengths.max()), len(self.ids)
        E = np.zeros((T, B, L))
        for b, e in enumerate(emissions):
            E[:len(e), b] = e
        path = viterbi_paths(E, lengths, self._pred, self._step_cost, self.config.cost_jump)
        return [path[:n, b] for b, n in enumerate(lengths)]

    def _result(self, track: Track, lanelet: np.ndarray, off_map: str | None = None) -> Match:
        """The match of a track from its lanelet per frame; ``off_map`` (a reason or None) from :meth:`off_map`."""
        m = self.map
        first = np.r_[0, np.flatnonzero(lanelet[1:] != lanelet[:-1]) + 1]   # frame where each lanelet begins
        seq = [int(v) for v in lanelet[first]]
        filled, changes, jumps, geometric = [seq[0]], [], [], []
        for frame, a, b in zip(first[1:], seq, seq[1:]):
            via = _connection(m, a, b)
            if via is None:
                jumps.append((a, b))
                filled.append(b)
                continue
            for x, y in zip((a,) + via, via + (b,)):
                if y in m.lanelets[x].neighbours:
                    changes.append((int(frame), x, y))
                elif y in m.lanelets[x].oncoming:
                    geometric.append((x, y, "oncoming"))
                elif y in m.lanelets[x].overlapping:
                    geometric.append((x, y, "overlapping"))
            filled += [*via, b]
        seq = tuple(filled)
        reason = off_map or ("no_connection" if jumps else None)
        entry, exit_ = _arms(m, seq)
        return Match(
            track_id=track.track_id, lanelet=lanelet, sequence=seq, follows_graph=reason is None,
            entry=entry, exit=exit_,
            starts_outer=entry is not None and m.entries[entry][0] == seq[0],
            ends_outer=exit_ is not None and m.exits[exit_][-1] == seq[-1],
            parked=bool(track.kin.speed.max() < self.config.parked_speed),
            lane_changes=tuple(changes), off_graph_reason=reason, jumps=tuple(jumps), geometric=tuple(geometric),
        )


def _connection(m: RoadMap, a: int, b: int) -> tuple[int, ...] | None:
    """The lanelets between a and b of a step a -> b: () for a successor, a lane change or a crossing to
    the oncoming lane or onto an overlapping lanelet, one lanelet for a step over a short successor or a diagonal lane change (changing
    on the first pair that are neighbours), None when the map has no such step."""
    la = m.lanelets[a]
    if b in la.successors or b in la.neighbours or b in la.oncoming or b in la.overlapping:
        return ()
    for x in la.successors:
        if b in m.lanelets[x].successors or b in m.lanelets[x].neighbours:
            return (x,)
    for x in la.neighbours:
        if b in m.lanelets[x].successors:
            return (x,)
    return None


def warm() -> None:
    """Load the matcher's compiled kernel (and numba's own start-up, about a second) in this process, with the
    argument types :meth:`MapMatcher._viterbi` passes: the workers a pool forks next inherit it."""
    viterbi_paths(np.zeros((1, 1, 1)), np.ones(1, np.int64), np.zeros((1, 1), np.int64), np.zeros((1, 1)), 1.0)


def _transitions(m: RoadMap, index: dict[int, int], c: MatchConfig) -> tuple[np.ndarray, np.ndarray]:
    """(L, P) predecessor indices of every lanelet and the cost of each step, padded with an infinite cost.

    Predecessors: successor steps, steps over one lanelet, lane changes to a side neighbour (at the
    cost of the neighbour kind), diagonal lane changes (a neighbour's successor or a successor's
    neighbour, at successor plus lane change cost) and geometric steps (to the oncoming lane beside, to an
    overlapping lanelet); the cheapest step counts when several coincide.
    """
    steps: list[dict[int, float]] = [{} for _ in index]

    def add(a: int, b: int, cost: float) -> None:
        if a in index and b in index and a != b:
            row = steps[index[b]]
            row[index[a]] = min(cost, row.get(index[a], np.inf))

    for a, la in m.lanelets.items():
        sides = [(n, c.cost_lane_change) for n in la.lane_changes] + [(n, c.cost_solid_change) for n in la.adjacent]
        for x in la.successors:
            add(a, x, c.cost_successor)
            for y in m.lanelets[x].successors:
                add(a, y, c.cost_skip)
            for y in m.lanelets[x].lane_changes:
                add(a, y, c.cost_successor + c.cost_lane_change)
            for y in m.lanelets[x].adjacent:
                add(a, y, c.cost_successor + c.cost_solid_change)
        for n, side_cost in sides:
            add(a, n, side_cost)
            for y in m.lanelets[n].successors:
                add(a, y, c.cost_successor + side_cost)
        for n in la.oncoming + la.overlapping:
            add(a, n, c.cost_geometric)
    width = max(1, max(len(r) for r in steps))
    pred = np.zeros((len(index), width), np.int64)
    cost = np.full((len(index), width), np.inf)
    for b, row in enumerate(steps):
        pred[b] = b
        pred[b, :len(row)] = list(row)
        cost[b, :len(row)] = list(row.values())
    return pred, cost


def _arms(m: RoadMap, seq: tuple[int, ...]) -> tuple[str | None, str | None]:
    """The entry arm passed before first reaching the ring and the exit arm taken after leaving it last.

    Tracks often start inside an arm (the recorded area is smaller than the map), so the arm is
    the chain containing the last lanelet before the ring, not the track's first lanelet.
    """
    ring = m.ring_lanelets
    on_ring = [k for k, lid in enumerate(seq) if lid in ring]
    if not on_ring:
        return m.arm_of(seq[0])[0], m.arm_of(seq[-1])[1]
    before, after = seq[:on_ring[0]], seq[on_ring[-1] + 1:]
    entry = m.arm_of(before[-1])[0] if before else None
    exit_ = m.arm_of(after[0])[1] if after else None
    return entry, exit_


def _points(xy: np.ndarray):
    import shapely
    return shapely.points(xy)
