"""Map matching and reference paths on a two-lane road: lane changes are matched, recorded and blended."""
from dataclasses import replace

import lanelet2
import numpy as np
import pytest
from lanelet2.core import AttributeMap, Lanelet, LineString3d, Point3d, SpeedLimit, TrafficSignsWithType

from roundabout_env.matching import MapMatcher
from roundabout_env.roadmap import RoadMap
from roundabout_env.synthetic.map import LANELET_TAGS, projector
from roundabout_env.tracks import Track

LANE = 3.5
INNER, OUTER = 20.0, 20.0 + LANE   # centreline radii of the two ring lanes


def two_lane_ring(path, divider: str, inner_clockwise: bool = False) -> RoadMap:
    """A two-lane ring (anticlockwise, centred at 0, 0) of four 90-degree lanelets per lane; the divider
    between the lanes is a dashed line (lane changes allowed) or a solid one; the inner lane may drive the
    other way (clockwise, the oncoming lane beside the outer one)."""
    ids = iter(range(1000, 5000))
    corners: dict = {}

    def arc(r, q, kind):
        th = np.linspace(q * np.pi / 2, (q + 1) * np.pi / 2, 13)
        pts = [corners.setdefault((r, (q + k // 12) % 4), Point3d(next(ids), r * np.cos(t), r * np.sin(t), 0.0))
               if k in (0, 12) else Point3d(next(ids), r * np.cos(t), r * np.sin(t), 0.0) for k, t in enumerate(th)]
        return LineString3d(next(ids), pts, AttributeMap({"type": "line_thin", "subtype": kind}))

    speed = SpeedLimit(next(ids), AttributeMap({"sign_type": "25mph"}), TrafficSignsWithType([]))
    speed.attributes["subtype"] = "speed_limit"
    lanelets = []
    for q in range(4):
        inner, mid, outer = arc(INNER - LANE / 2, q, "solid"), arc(INNER + LANE / 2, q, divider), arc(OUTER + LANE / 2, q, "solid")
        inner_lane = (mid.invert(), inner.invert()) if inner_clockwise else (inner, mid)
        for left, right in (inner_lane, (mid, outer)):   # anticlockwise: the left bound is the inner one
            ll = Lanelet(next(ids), left, right, AttributeMap(LANELET_TAGS))
            ll.addRegulatoryElement(speed)
            lanelets.append(ll)
    lanelet2.io.write(str(path), lanelet2.core.createMapFromLanelets(lanelets), projector())
    return RoadMap.load(path)


def lane_changing_track(change_at: float = 2.2, length: float = 0.6) -> Track:
    """Anticlockwise on the outer lane, moving to the inner one between angles change_at and + length."""
    th = np.arange(0.2, 5.8, 0.035)
    u = np.clip((th - change_at) / length, 0, 1)
    r = OUTER - LANE * u ** 3 * (10 - 15 * u + 6 * u ** 2)
    xy = np.c_[r * np.cos(th), r * np.sin(th)]
    v = np.gradient(xy, 0.1, axis=0)
    return Track(1, "car", np.arange(len(th)), xy, v, np.arctan2(v[:, 1], v[:, 0]), 4.5, 1.8)


@pytest.mark.parametrize("divider", ["dashed", "solid"])
def test_a_lane_changing_track_follows_the_graph_and_records_the_change(tmp_path, divider):
    m = two_lane_ring(tmp_path / "ring.osm", divider)
    radius = {lid: np.hypot(*l.centerline.T).mean() for lid, l in m.lanelets.items()}
    outer = [lid for lid in m.lanelets if radius[lid] > INNER + 1]
    assert len(m.ring) == 4 and set(m.ring) == set(outer)          # the longest cycle: the outer lane
    assert m.ring_lanes == 2 and m.ring_lanelets == set(m.lanelets)
    side = m.lanelets[outer[0]].lane_changes if divider == "dashed" else m.lanelets[outer[0]].adjacent
    assert len(side) == 1 and m.side_neighbours(outer[0]) == (side, ())   # the inner lane is on the left
    track = lane_changing_track()
    match = MapMatcher(m).match([track])[0]
    assert match.follows_graph and match.off_graph_reason is None and match.jumps == ()
    assert len(match.lane_changes) == 1
    frame, a, b = match.lane_changes[0]
    assert a in outer and b not in outer and b in m.lanelets[a].neighbours
    assert 2.2 <= np.arctan2(*track.xy[frame, ::-1]) <= 2.8                 # during the manoeuvre
    # the route's reference path is a smooth blend, not a kink, and its room spans both lanes
    ref = m.reference_path(match.sequence)
    r = np.hypot(*ref.xy.T)
    assert abs(r[0] - OUTER) < 0.1 and abs(r[-1] - INNER) < 0.1
    assert np.abs(np.diff(ref.heading)).max() < 0.1 and np.abs(ref.curvature).max() < 1.5 / INNER
    assert ref.left_width[0] == pytest.approx(1.5 * LANE, abs=0.1)
    assert ref.right_width[-1] == pytest.approx(1.5 * LANE, abs=0.1)


def test_a_track_that_keeps_its_lane_has_no_lane_change(tmp_path):
    """A change costs, so driving near the divider does not make the matcher weave between the lanes."""
    m = two_lane_ring(tmp_path / "ring.osm", "dashed")
    track = lane_changing_track(change_at=100.0)
    drift = replace(track, xy=track.xy * (1 - 1.2 / OUTER))      # 1.2 m towards the divider
    for t in (track, drift):
        match = MapMatcher(m).match([t])[0]
        assert match.follows_graph and match.lane_changes == ()
        assert set(match.sequence) <= set(m.ring)


def test_driving_past_an_open_end_of_the_map_is_not_leaving_it(tmp_path):
    """The recorded area may reach beyond the map's last lanelet; leaving the map in the middle is off the map."""
    m = two_lane_ring(tmp_path / "ring.osm", "dashed")
    # the ring has no open end, so driving off it radially is leaving the map wherever it happens
    track = lane_changing_track(change_at=100.0)
    out = replace(track, xy=np.r_[track.xy[:-20], track.xy[-20:] * np.linspace(1.1, 2.0, 20)[:, None]])
    assert MapMatcher(m).match([out])[0].off_graph_reason == "off_map"


def test_a_track_that_begins_before_an_open_end_of_the_map_follows_the_graph():
    from roundabout_env.dataset import read_tracks
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    root = default_root()
    matcher = MapMatcher(RoadMap.load(root / "maps" / f"{SYNTHETIC_SCENARIO}.osm"))
    tracks = read_tracks(root / "recorded_trackfiles" / SYNTHETIC_SCENARIO / "vehicle_tracks_000.csv")[:20]
    track, match = next((t, mt) for t, mt in zip(tracks, matcher.match(tracks)) if mt.starts_outer and mt.follows_graph)
    back = track.xy[0] - (track.xy[1] - track.xy[0]) / np.hypot(*(track.xy[1] - track.xy[0])) * np.arange(20, 0, -1)[:, None]
    n = len(back)
    longer = Track(track.track_id, "car", np.arange(len(track) + n), np.r_[back, track.xy], np.r_[np.repeat(track.vxy[:1], n, 0), track.vxy],
                   np.r_[np.repeat(track.psi[:1], n), track.psi], track.length, track.width)
    again = matcher.match([longer])[0]
    assert matcher.off_map([longer], [again.lanelet]) == [None]      # 20 m before the map's first lanelet
    assert again.follows_graph and again.route == match.route
    # coming onto the same lanelet from beside it, not through its open end, is leaving the map
    lane = matcher.map.lanelets[match.sequence[0]].centerline
    normal = np.array([-(lane[1] - lane[0])[1], (lane[1] - lane[0])[0]]) / np.hypot(*(lane[1] - lane[0]))
    side = track.xy[0] + normal * np.arange(20, 0, -1)[:, None]
    beside = replace(longer, xy=np.r_[side, track.xy])
    assert matcher.match([beside])[0].off_graph_reason == "off_map"


def test_driving_the_ring_the_wrong_way_is_not_following_it(tmp_path):
    """A vehicle is not matched to a lanelet it drives against; on the map's lanes all the way round, it is
    ``wrong_way``."""
    m = two_lane_ring(tmp_path / "ring.osm", "dashed")
    track = lane_changing_track(change_at=100.0)
    back = replace(track, xy=track.xy[::-1].copy(), vxy=-track.vxy[::-1])
    match = MapMatcher(m).match([back])[0]
    assert not match.follows_graph and match.off_graph_reason == "wrong_way" and match.route is None


def test_a_u_turn_onto_the_oncoming_lane_is_a_geometric_step(tmp_path):
    """The lanes share a bound but drive opposite ways: the routing graph has no step between them, the map's
    geometry does (a U-turn, a turn across the oncoming lane into a driveway)."""
    m = two_lane_ring(tmp_path / "ring.osm", "solid", inner_clockwise=True)
    outer = [lid for lid in m.lanelets if np.hypot(*m.lanelets[lid].centerline.T).mean() > INNER + 1]
    assert all(len(m.lanelets[o].oncoming) == 1 and not m.lanelets[o].neighbours for o in outer)
    th = np.arange(0.2, 2.6, 0.035)                           # anticlockwise on the outer lane ...
    turn = np.linspace(0, np.pi, 40)                          # ... a U-turn to the inner lane ...
    mid_r = (INNER + OUTER) / 2
    u_xy = np.c_[mid_r * np.cos(th[-1]) + LANE / 2 * np.cos(th[-1]) * np.cos(turn),
                 mid_r * np.sin(th[-1]) + LANE / 2 * np.sin(th[-1]) * np.cos(turn)] + \
        np.c_[-np.sin(th[-1]), np.cos(th[-1])] * (1.5 * np.sin(turn))[:, None]
    back = th[-1] - np.arange(1, 60) * 0.035                  # ... and clockwise back on the inner lane
    xy = np.r_[np.c_[OUTER * np.cos(th), OUTER * np.sin(th)], u_xy, np.c_[INNER * np.cos(back), INNER * np.sin(back)]]
    v = np.gradient(xy, 0.1, axis=0)
    match = MapMatcher(m).match([Track(1, "car", np.arange(len(xy)), xy, v, np.arctan2(v[:, 1], v[:, 0]), 4.5, 1.8)])[0]
    assert match.follows_graph and match.jumps == () and match.lane_changes == ()
    assert [r for _, _, r in match.geometric] == ["oncoming"]
    a, b, _ = match.geometric[0]
    assert a in outer and b in m.lanelets[a].oncoming


def test_lanelets_drawn_over_each_other_the_same_way_overlap():
    """Two lanes merging, drawn as lanelets that overlap without a shared bound, overlap; one crossing them
    does not."""
    from roundabout_env.lanelets import Lane, _overlapping

    def lane(lid, start, end, width=3.5):
        c = np.linspace(start, end, 20)
        d = (np.array(end) - start) / np.hypot(*(np.array(end) - start))
        n = np.array([-d[1], d[0]]) * width / 2
        return Lane(lid, c, c + n, c - n, (), ())

    lanes = {1: lane(1, (0.0, 0.0), (30.0, 0.0)), 2: lane(2, (0.0, 1.5), (30.0, 0.5)), 3: lane(3, (15.0, -15.0), (15.0, 15.0))}
    assert _overlapping(lanes, 1) == (2,) and _overlapping(lanes, 2) == (1,) and _overlapping(lanes, 3) == ()


def test_the_env_road_network_has_the_ring_lanes_side_by_side(tmp_path):
    from roundabout_env.env.road import MapRoadNetwork
    m = two_lane_ring(tmp_path / "ring.osm", "dashed")
    net = MapRoadNetwork(m)
    for outer in m.ring:
        (inner,), () = m.side_neighbours(outer)
        a, b = net.index_of[inner], net.index_of[outer]
        assert a[:2] == b[:2] and (a[2], b[2]) == (0, 1)          # one edge, the inner (left) lane first
        assert net.side_lanes(b) == [a]
    lanes = [net.index_of[r] for r in m.ring]
    assert all(net.next_lane(x)[:2] == y[:2] for x, y in zip(lanes, lanes[1:] + lanes[:1]))


def test_ep_map_two_lane_arms(real_root):
    """EP: two-lane entries whose lanes are side neighbours across a solid line; its env road network builds
    (it has a 0.96 m lanelet, shorter than highway-env's spline step) with those lanes side by side."""
    from roundabout_env.env.road import MapRoadNetwork
    m = RoadMap.load(real_root / "maps" / "DR_USA_Roundabout_EP.osm")
    assert m.ring_lanes == 1
    assert {k: len(v) for k, v in m.arm_lanes(m.entries).items()} == {"E": 2, "NW": 2, "S": 2, "W": 1}
    left, right = m.side_neighbours(30029)
    assert left == () and right == (30003,) and m.lanelets[30029].adjacent == (30003,)
    net = MapRoadNetwork(m)
    assert net.side_lanes(net.index_of[30029]) == [net.index_of[30003]]
    assert min(m.lanelets[i].length for i in m.lanelets) < 1.0
