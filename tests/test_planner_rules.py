"""The SMIRL planner's rules, each on a constructed scene: the corridor narrowing ahead of an exit, the smoothed
route, the cost to go, the interaction vehicle (a crossing one, never a leader) and the off-road fallback."""
from __future__ import annotations

import numpy as np
import pytest

from irl.model.reward import LinearReward
from irl.rl.planner import PlannerConfig, SMIRLPlanner, corridor_excess, smoothed
from roundabout_env.env.planning import PlanningProblem
from roundabout_env.episode import Agents
from roundabout_env.kinematics import DT
from roundabout_env.reference import ReferencePath

COSTS = LinearReward(("a_lon", "j_lon", "a_lat", "v_des"), (1.0, 1.0, 1.0, 1.0), (1.0, 1.0, 1.0, 1.0))


def straight(length=100.0, room=7.0):
    x = np.arange(0.0, length + 0.5, 1.0)
    return ReferencePath(np.c_[x, np.zeros_like(x)], np.full(len(x), room), np.full(len(x), room))


def problem(ref, agents=None, xy=(10.0, 0.0), speed=5.0, n=31):
    ag = agents if agents is not None else Agents.empty(n)
    return PlanningProblem(key="scene@0", reference=ref, v_des=10.0, length=4.5, width=1.8, agents=ag,
                           initial_state={"xy": np.array(xy, float), "heading": 0.0, "speed": speed, "a_lon": 0.0},
                           n=n)


def test_corridor_narrows_ahead_of_a_narrow_exit_not_only_at_it():
    ref = straight()
    narrow = ref.s >= 60.0                      # a wide ring (7 m each side) then a 2 m exit lane
    ref = ReferencePath(ref.xy, np.where(narrow, 2.0, 7.0), np.where(narrow, 2.0, 7.0))
    far_out = -4.0
    # 20 m before the exit, 4 m out is already outside: the ego must start back while it can still steer in
    assert corridor_excess(ref, 40.0, far_out, 0.9, 10.0, 0.1) > 0.5
    # the pointwise room alone (no look ahead) would allow it there
    assert 7.0 - 0.9 > abs(far_out)
    # far enough before the exit it is inside; at the exit the bound is the exit's room
    assert corridor_excess(ref, 5.0, far_out, 0.9, 10.0, 0.1) == 0.0
    assert corridor_excess(ref, 70.0, -1.5, 0.9, 10.0, 0.1) == pytest.approx(1.5 - 1.1)
    # what the road rules allow past the lanelets widens it, max_offset caps it
    assert corridor_excess(ref, 70.0, -1.5, 0.9, 10.0, 0.1, beyond=0.5) == 0.0
    assert corridor_excess(ref, 5.0, far_out, 0.9, 2.0, 0.1) == pytest.approx(2.0)


def test_smoothed_route_rounds_a_kink_and_stays_inside_its_room():
    a = np.c_[np.arange(0.0, 40.0), np.zeros(40)]
    b = np.c_[np.full(40, 40.0), np.arange(0.0, 40.0)]      # a right-angle corner where two centrelines meet
    xy = np.vstack([a, b])
    ref = ReferencePath(xy, np.full(len(xy), 3.0), np.full(len(xy), 3.0))
    sm = smoothed(ref, 8.0, keep=1.2)
    assert np.abs(ref.curvature).max() > 0.5
    assert np.abs(sm.curvature).max() < 0.5 * np.abs(ref.curvature).max()
    s, d = ref.project(sm.xy)
    assert (np.abs(d) <= 3.0 - 1.2 + 0.3).all()                     # cut inside the room, not off it
    assert np.abs(d[:5]).max() < 0.05 and np.abs(d[-5:]).max() < 0.05   # on the straights, where they were
    assert s[0] < 0.5 and s[-1] > ref.length - 0.5
    assert smoothed(ref, 0.0) is ref


def test_cost_to_go_pays_for_the_metres_a_candidate_drives():
    planner = SMIRLPlanner(COSTS)
    p = problem(straight())
    t = np.arange(p.n) * DT
    slow = np.c_[10.0 + 2.0 * t, np.zeros(p.n)]
    fast = np.c_[10.0 + 8.0 * t, np.zeros(p.n)]
    xy = np.stack([slow, fast])
    ctg = planner.cost_to_go(p, xy)
    assert ctg[1] > ctg[0] > 0
    # over a horizon the cost reward itself prefers crawling (a_lat, j_lon are 0 on a straight, v_des is not)
    # only in part: with the remaining route priced in, driving on is worth what it saves later
    scores = np.asarray(COSTS.score(xy, planner.context(p, None, xy)))
    assert (scores + ctg)[1] - (scores + ctg)[0] > scores[1] - scores[0]


def _agents(rows: list[np.ndarray], n: int) -> Agents:
    xy = np.stack(rows)
    step = np.diff(xy, axis=1)
    h = np.concatenate([np.arctan2(step[..., 1], step[..., 0]), np.arctan2(step[:, -1:, 1], step[:, -1:, 0])], 1)
    sp = np.concatenate([np.hypot(step[..., 0], step[..., 1]) / DT, np.zeros((len(rows), 1))], 1)
    k = len(rows)
    return Agents(np.arange(k) + 100, xy, h, sp, np.full(k, 4.5), np.full(k, 1.8), np.ones((k, n), bool))


def test_interaction_vehicle_is_the_one_crossing_the_route_ahead_never_a_leader():
    planner = SMIRLPlanner(LinearReward(("v_des", "fut_dist", "fut_int_dist"), (1.0, 1.0, 1.0), (1.0, 1.0, 1.0)))
    n = 31
    t = np.arange(n) * DT
    leader = np.c_[18.0 + 5.0 * t, np.zeros(n)]                  # on the route 8 m ahead, driving its way
    crossing = np.c_[np.full(n, 35.0), -12.0 + 5.0 * t]           # comes onto the route 25 m ahead from the side
    assert planner.other_vehicle(problem(straight(), _agents([leader], n))) is None
    other = planner.other_vehicle(problem(straight(), _agents([leader, crossing], n)))
    assert other is not None and other.interaction.other_id == 101
    assert other.interaction.ego_s0 == pytest.approx(25.0, abs=1.0)      # the conflict point on the route


class _Road:
    """A drivable area y <= 2 m (a road whose left edge is y = 2), for the off-road fallback."""

    def on_road(self, xy, margin=0.0):
        return np.asarray(xy)[..., 1] <= 2.0 + margin


class _Env:
    network = _Road()

    class cfg:
        offroad_margin, offroad_corner_margin = 0.5, 1.5


def test_an_ego_off_the_road_takes_the_candidates_most_on_it_and_one_on_it_brakes():
    planner = SMIRLPlanner(COSTS, PlannerConfig(max_offset=10.0))
    planner.env = _Env()
    n = 31
    t = np.arange(n) * DT
    ref = straight(room=10.0)

    def lane(y0, y1):
        return np.c_[10.0 + 5.0 * t, np.linspace(y0, y1, n)]

    # beside the road (y = 5): one candidate comes back onto it, one stays off; none is on it all along
    off = problem(ref, xy=(10.0, 5.0))
    keep = planner.in_lanes(off, np.stack([lane(5.0, -1.0), lane(5.0, 5.0)]))
    assert keep.tolist() == [True, False]
    # on the road with every candidate leaving it: none (the env brakes along the route)
    on = problem(ref, xy=(10.0, 0.0))
    assert not planner.in_lanes(on, np.stack([lane(0.0, 8.0), lane(0.0, 6.0)])).any()


@pytest.mark.parametrize("field, value", [("max_offset", -0.5), ("reference_smoothing", -1.0),
                                          ("lane_tolerance", -0.1), ("approach_length", 0.0),
                                          ("a_lat_styles", ()), ("a_lat_styles", (1.8, -1.0))])
def test_planner_config_refuses_a_negative_length_or_no_lateral_style(field, value):
    with pytest.raises(ValueError, match=f"PlannerConfig.{field}"):
        PlannerConfig(**{field: value})
