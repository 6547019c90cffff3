"""SMIRLRoundabout-v0's observations: the route frame (straight and curved references), positions scaled by
each map's extent, the offered observation types under check_env, refused types and bad values."""
from __future__ import annotations

import os
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import numpy as np
import pytest

from irl.data.demonstrations import Demonstration
from roundabout_env.env import ConfigError, SMIRLRoundaboutEnv
from roundabout_env.env.config import OBSERVATION_TYPES
from roundabout_env.env.observation import route_frame
from roundabout_env.episode import Agents
from roundabout_env.reference import ReferencePath, resample_polyline
from test_env import R, toy_env, toy_route

RAW = {"observation": {"normalize": False, "route_curvature_ahead": [5.0, 10.0, 20.0]}}


def _route_at(env, s: float, d: float, heading_error: float) -> np.ndarray:
    """The route frame the env observes with the ego put at Frenet (s, d), turned by ``heading_error``."""
    ref = env.demonstration.reference
    ego = env.vehicle
    ego.position = ref.frenet_point(s, d)
    ego.heading = float(ref.point(s)[1]) + heading_error
    return env.observation_type.split(env.observation_type.observe())[1]


def test_route_frame_on_a_straight_reference():
    ref = ReferencePath(np.c_[np.arange(0.0, 101.0), np.zeros(101)], np.full(101, 2.0), np.full(101, 2.0))
    s, d, dh, curv = route_frame(ref, np.array([30.0, 1.5]), 0.2, (5.0, 40.0))
    assert (float(s), float(d), float(dh)) == pytest.approx((30.0, 1.5, 0.2))
    np.testing.assert_allclose(curv, 0.0, atol=1e-12)
    _, d, dh, _ = route_frame(ref, np.array([[10.0, -0.5]]), [2 * np.pi - 0.1], (5.0,))   # right of it, wrapped
    assert (float(d[0]), float(dh[0])) == pytest.approx((-0.5, -0.1))


def test_route_frame_on_a_circle():
    a = np.linspace(0.0, np.pi, 200)
    c = resample_polyline(20.0 * np.c_[np.cos(a), np.sin(a)], 1.0)
    ref = ReferencePath(c, np.full(len(c), 2.0), np.full(len(c), 2.0))
    p = 21.0 * np.array([np.cos(1.0), np.sin(1.0)])          # 1 m outside the anticlockwise arc: to its right
    s, d, dh, curv = route_frame(ref, p, 1.0 + np.pi / 2 + 0.1, (5.0, 10.0))
    assert float(s) == pytest.approx(20.0, abs=0.02) and float(d) == pytest.approx(-1.0, abs=0.01)
    assert float(dh) == pytest.approx(0.1, abs=0.01)
    np.testing.assert_allclose(curv, 1 / 20.0, rtol=0.01)   # a left turn of radius 20 m


def test_env_observes_the_route_frame_on_the_toy_route():
    env = toy_env(config=RAW).unwrapped
    env.reset(seed=0)
    names = env.observation_type.route_names
    assert names == ("lateral_offset", "heading_error", "curvature_5m", "curvature_10m", "curvature_20m",
                     "remaining_distance", "speed_limit")
    ref = toy_route(env.road_map)
    goal = float(ref.project(np.asarray(env.demonstration.xy, float)[-1])[0])   # where the drive ends
    assert goal == pytest.approx(env.goal_s)
    # on the straight entry (60 m long): no curvature within 20 m ahead
    route = _route_at(env, 20.0, 0.8, -0.3)
    np.testing.assert_allclose(route, [0.8, -0.3, 0, 0, 0, goal - 20.0, 11.18], atol=1e-6)
    # on the ring, anticlockwise with radius R: curvature 1 / R ahead, offset to the right negative
    route = _route_at(env, 80.0, -1.2, 0.25)
    np.testing.assert_allclose(route[:2], [-1.2, 0.25], atol=0.02)
    # the toy ring is a polyline of 1.4 m chords resampled every metre: its finite-difference curvature
    # wobbles by about 12 % around 1 / R
    np.testing.assert_allclose(route[2:5], 1 / R, rtol=0.15)
    assert route[5] == pytest.approx(goal - 80.0, abs=0.05)
    # normalised: each entry mapped from its route_range onto [-1, 1]
    env = toy_env().unwrapped
    env.reset(seed=0)
    norm = _route_at(env, 20.0, 0.8, -0.3)
    assert norm[:2] == pytest.approx([0.8 / 5.0, -0.3 / np.pi], abs=1e-6)
    assert norm[-1] == pytest.approx(11.18 / 20.0, abs=1e-6)
    assert -1 < norm[-2] < 1


def test_route_off_gives_the_kinematics_rows():
    env = toy_env(config={"observation": {"route": False}})
    obs, _ = env.reset(seed=0)
    assert obs.shape == (8, 7) == env.observation_space.shape


def _far_end_demo(road_map) -> Demonstration:
    """A short drive along the lanelet that reaches farthest from the map's centre, ending at its far point."""
    centre = np.asarray(road_map.center)
    lid, lane = max(road_map.lanelets.items(), key=lambda kv: np.abs(kv[1].centerline - centre).max())
    c = resample_polyline(np.asarray(lane.centerline, float), 1.0)
    far = int(np.abs(c - centre).max(1).argmax())
    c = c if far > len(c) // 2 else c[::-1]
    far = max(int(np.abs(c - centre).max(1).argmax()), 12)
    ref = ReferencePath(c, np.full(len(c), 2.0), np.full(len(c), 2.0), (lid,))
    xy = c[far - 12: far + 1]
    return Demonstration(key="map/000/0", kind="NID", scenario="map", file_index=0, track_id=0,
                         frames=np.arange(len(xy)), xy=xy, length=4.5, width=1.8, route=("a", "b"),
                         lanelets=(lid,), reference=ref, v_des=road_map.speed_limit, agents=Agents.empty(len(xy)),
                         split="train")


def test_positions_are_not_clipped_on_any_interaction_map(real_root):
    from roundabout_env.roadmap import RoadMap
    maps = sorted(p for p in (real_root / "maps").glob("*.osm") if not p.name.startswith("."))  # hidden: not data
    assert maps, f"no maps in {real_root / 'maps'}"
    for path in maps:
        road_map = RoadMap.load(path)
        demo = _far_end_demo(road_map)
        env = SMIRLRoundaboutEnv(config={"observation": {"route": False}}, demonstrations=[demo], road_map=road_map)
        f = list(env.cfg.observation.features)
        cols = [f.index("x"), f.index("y")]
        net = env.network
        ego_xy = []
        env.reset(seed=0)
        for _ in range(len(demo.xy) - 2):
            obs, *_ = env.step(env.log_action())
            ego_xy.append(obs[0, cols])
        far = np.abs(np.asarray(ego_xy)).max()
        assert far < 1.0, f"{path.name}: the ego's position clips ({far:.3f})"
        # the drive reaches the outer arm: a ±50 m range (the old default) would have clipped it
        assert far * (net.extent + env.cfg.observation.map_margin) > 50.0, path.name
        bounds = np.concatenate([np.r_[l.left, l.right] for l in road_map.lanelets.values()]) - net.centre
        assert np.abs(bounds).max() / (net.extent + env.cfg.observation.map_margin) < 1.0, path.name


@pytest.mark.parametrize("action", ["continuous", "proposal"])
@pytest.mark.parametrize("obs_type", OBSERVATION_TYPES)
def test_check_env_passes_for_every_offered_observation_type(obs_type, action):
    import gymnasium
    from gymnasium.utils.env_checker import check_env
    from roundabout_env.registration import ENV_ID
    cfg = {"observation": {"type": obs_type}, "action": {"type": action, "n_proposals": 4}}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gymnasium.make(ENV_ID, config=cfg).unwrapped, skip_render_check=True)
    messages = [str(w.message) for w in caught if "env_checker" in w.filename]
    if action == "continuous":
        assert not messages, messages
    else:   # the proposals' progress and cost rows have no finite bound (roundabout_env.env.planning)
        assert all("infinity" in m for m in messages), messages


@pytest.mark.parametrize("obs_type, message", [("TimeToCollision", "not offered: highway-env's TimeToCollision"),
                                               ("KinematicsGoal", "not offered: highway-env's KinematicsGoal"),
                                               ("Grayscale", "is not one of")])
def test_refused_observation_types_fail_at_configuration(obs_type, message):
    with pytest.raises(ConfigError, match=message):
        toy_env(config={"observation": {"type": obs_type}})


@pytest.mark.parametrize("observation, message", [
    ({"route": "yes"}, "observation.route: .yes. has the wrong type"),
    ({"type": "LidarObservation", "route": True}, "only available with type 'Kinematics'"),
    ({"route_curvature_ahead": [5.0, -1.0]}, "route_curvature_ahead must be distances >= 0"),
    ({"route_curvature_ahead": []}, "route_curvature_ahead must be distances >= 0"),
    ({"route_range": {"curvature": [0.2, -0.2]}}, r"route_range\['curvature'\] must be \[min, max\]"),
    ({"route_range": {"speed": [0, 1]}}, "route_range must have the keys"),
    ({"map_margin": -1.0}, "map_margin must be >= 0"),
])
def test_bad_observation_values_are_named(observation, message):
    with pytest.raises(ConfigError, match=message):
        toy_env(config={"observation": observation})
