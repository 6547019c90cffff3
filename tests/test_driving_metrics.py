"""SMIRLRoundabout-v0's driving metrics and termination reasons, on the toy roundabout and constructed cases."""
from __future__ import annotations

import numpy as np
import pytest

from roundabout_env.env.metrics import COMFORT, comfort, footprint, time_to_collision
from test_env import toy_env


def _run(env, action, steps: int):
    info = {}
    for _ in range(steps):
        _, _, term, trunc, info = env.step(np.asarray(action, np.float32))
        if term or trunc:
            return term, trunc, info
    return False, False, info


def _follow_log(env) -> dict:
    """Drive the ego along its demonstration to the end of the episode; the last step's info."""
    while True:
        _, _, term, trunc, info = env.step(env.log_action())
        if term or trunc:
            return info


def test_termination_names_why_the_episode_ended():
    env = toy_env(config={"horizon": 5})
    env.reset(seed=0)
    env.vehicle.position = env.road.vehicles[1].position.copy()
    term, _, info = _run(env, [0, 0], 1)
    assert term and info["termination"] == "collision" == info["metrics"]["termination"]
    env = toy_env(config={"horizon": 60})
    env.reset(seed=0)
    env.vehicle.heading += np.pi / 2   # off the entry road
    term, _, info = _run(env, [1, 0], 30)
    assert term and info["termination"] == "offroad"
    env = toy_env(config={"horizon": 5})
    env.reset(seed=0)
    term, trunc, info = _run(env, [0, 0], 10)
    assert trunc and not term and info["termination"] == "horizon"
    env = toy_env(config={"horizon": 400})
    env.reset(seed=0)
    ref = env.demonstration.reference
    env.vehicle.position, _ = ref.point(env.goal_s - 0.3)
    env.vehicle.heading = float(ref.point(env.goal_s - 0.3)[1])
    env.agents = []   # nobody in the way
    env.index_agents()
    term, _, info = _run(env, [0, 0], 5)
    assert term and info["termination"] == "goal" and info["metrics"]["reached_goal"]


def test_offroad_is_sticky_and_measured_on_the_footprint():
    env = toy_env(config={"terminate_on_offroad": False, "horizon": 20, "offroad_corner_margin": 0.5})
    env.reset(seed=0)
    ego, ref = env.vehicle, env.demonstration.reference
    s0 = float(ref.project(ego.position)[0])
    # the entry lane is 4 m wide: a centre 1.9 m left of the centreline keeps the centre on the road but puts
    # the left corners (half width 0.9 m) 0.8 m outside it, beyond the 0.5 m margin
    ego.position = ref.frenet_point(s0, 1.9)
    _run(env, [0, 0], 1)
    assert env.network.on_road(ego.position).all() and not env.offroad   # the centre rule: on the road
    ego.position = ref.frenet_point(float(ref.project(ego.position)[0]), 0.0)   # back on the centreline
    _, trunc, info = _run(env, [0, 0], 30)
    m = info["metrics"]
    assert trunc and m["offroad"] and not m["drivable_area_compliance"] and m["offroad_frames"] >= 1
    env.reset(seed=0)
    info = _follow_log(env)
    assert not info["metrics"]["offroad"] and info["metrics"]["offroad_frames"] == 0


def test_wrong_way_driving_is_measured_against_the_lanes():
    env = toy_env(config={"horizon": 25, "terminate_on_offroad": False, "action": {"steering_range": [-0.01, 0.01]}})
    env.reset(seed=0)
    env.agents = []
    env.index_agents()
    env.vehicle.heading += np.pi   # on the straight entry, facing back out at 8 m/s
    env.vehicle.speed = 8.0
    _, trunc, info = _run(env, [0, 0], 30)
    m = info["metrics"]
    assert m["wrong_way"] and m["max_wrong_way_progress_m"] > 5.0 and m["driving_direction_compliance"] == 0.0
    env.reset(seed=0)
    info = _follow_log(env)
    assert not info["metrics"]["wrong_way"] and info["metrics"]["driving_direction_compliance"] == 1.0


def test_time_to_collision_and_gap_of_vehicles_head_on():
    # ego at the origin heading +x at 6 m/s; a car 20 m ahead coming towards it at 4 m/s: the 4.5 m long
    # boxes touch when the 15.5 m between their bumpers is closed at 10 m/s, after 1.55 s (grid 0.1 s: 1.6)
    others = {"xy": np.array([[20.0, 0.0], [0.0, 30.0]]), "heading": np.array([np.pi, 0.0]),
              "speed": np.array([4.0, 0.0]), "length": np.array([4.5, 4.5]), "width": np.array([1.8, 1.8])}
    assert time_to_collision(np.zeros(2), 0.0, 6.0, 4.5, 1.8, others) == pytest.approx(1.6)
    others["xy"][0, 1] = 3.0   # passing 3 m to the side: no collision
    assert time_to_collision(np.zeros(2), 0.0, 6.0, 4.5, 1.8, others) == np.inf
    corners = footprint(np.array([1.0, 2.0]), np.pi / 2, 4.0, 2.0)
    np.testing.assert_allclose(sorted(map(tuple, corners.round(9))), [(0, 0), (0, 4), (2, 0), (2, 4)], atol=1e-9)

    env = toy_env(config={"horizon": 3})
    env.reset(seed=0)
    ego = env.vehicle
    a = env.road.vehicles[1]
    gap0 = np.hypot(*(a.position - ego.position)) - (ego.LENGTH + a.LENGTH) / 2
    _, _, info = _run(env, [0, 0], 3)
    # the toy's agents drive the ego's route ahead of it: the first is 12 m ahead along the straight entry
    assert info["metrics"]["min_gap_m"] == pytest.approx(gap0, abs=1.0)


def test_comfort_against_nuplan_limits():
    t = np.arange(40) * 0.1
    gentle = np.c_[5.0 * t + 0.5 * 1.0 * t ** 2, np.zeros(40)]     # 1 m/s^2
    harsh = np.c_[5.0 * t + 0.5 * 3.5 * t ** 2, np.zeros(40)]      # 3.5 m/s^2 > nuPlan's 2.40
    c = comfort(gentle)
    assert c["max_lon_accel"] == pytest.approx(1.0, abs=1e-6) and c["ego_is_comfortable"]
    assert c["max_abs_lat_accel"] == pytest.approx(0.0, abs=1e-9)
    h = comfort(harsh)
    assert h["max_lon_accel"] == pytest.approx(3.5, abs=1e-6) and not h["ego_is_comfortable"]
    assert h["max_lon_accel"] > COMFORT.max_lon_accel
    r, w = 20.0, 0.5   # a circle at 10 m/s: a_lat = v^2 / r = 5 m/s^2 > 4.89
    circle = r * np.c_[np.cos(w * t), np.sin(w * t)]
    # the Savitzky-Golay fit's one-sided ends overshoot a little
    assert comfort(circle)["max_abs_lat_accel"] == pytest.approx(5.0, rel=0.05)
    assert not comfort(circle)["ego_is_comfortable"]


def test_speed_over_the_limit():
    env = toy_env(config={"horizon": 20})
    env.reset(seed=0)
    env.agents = []
    env.index_agents()
    env.vehicle.speed = env.demonstration.v_des + 3.0
    _, _, info = _run(env, [0, 0], 20)
    m = info["metrics"]
    assert m["max_speed_limit_excess"] == pytest.approx(3.0, abs=1e-6)
    assert 0.0 <= m["speed_limit_compliance"] < 1.0


def test_drivable_area_goes_on_beyond_the_maps_open_ends_only():
    import shapely
    from roundabout_env.env.road import OPEN_END, MapRoadNetwork, _open_ends
    from test_env import R, toy_map
    m = toy_map()
    net = MapRoadNetwork(m)
    lanelets_only = shapely.union_all([shapely.Polygon(np.r_[ll.left, ll.right[::-1]]) for ll in m.lanelets.values()])
    # the entry's start and the exit's end (x = -60) are open; the ring's joints and the arms' ends at the
    # ring are continued by other lanelets
    assert len(_open_ends(m, lanelets_only)) == 2
    beyond = np.array([[-60 - OPEN_END / 2, -R], [-60 - OPEN_END / 2, R]])
    assert not shapely.contains_xy(lanelets_only, beyond[:, 0], beyond[:, 1]).any()
    assert net.on_road(beyond).all()
    assert not net.on_road(np.array([[-60 - 2 * OPEN_END, -R], [-30, -R - 6.0]])).any()
