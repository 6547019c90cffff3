"""The SMIRL sampler on small hand-built demonstrations (a straight 200 m road, a ring-like curve)."""
from __future__ import annotations

import numpy as np
import pytest
import shapely

from irl.data.demonstrations import Demonstration, Interaction
from roundabout_env.episode import Agents
from irl.sampler import SampleSet, SamplerConfig, sample, sample_split
from irl.sampler.collision import collides
from roundabout_env.cache import CacheWarning
from roundabout_env.kinematics import DT
from roundabout_env.reference import ReferencePath

EGO_L, EGO_W = 4.5, 1.8


def straight_ref(length=200.0, half=1.75):
    x = np.arange(0, length + 1e-9, 1.0)
    return ReferencePath(np.c_[x, np.zeros_like(x)], np.full(len(x), half), np.full(len(x), half))


def make_agents(xy, length=4.5, width=1.8, n=None):
    if xy is None:
        return Agents(np.zeros(0, int), np.zeros((0, n, 2)), np.zeros((0, n)), np.zeros((0, n)), np.zeros(0),
                      np.zeros(0), np.zeros((0, n), bool))
    xy = np.asarray(xy, float)
    A, N = xy.shape[:2]
    d = np.gradient(xy, DT, axis=1)
    speed = np.hypot(d[..., 0], d[..., 1])
    heading = np.where(speed > 0.1, np.arctan2(d[..., 1], d[..., 0]), 0.0)
    return Agents(np.arange(100, 100 + A), xy, heading, speed, np.full(A, length), np.full(A, width),
                  np.ones((A, N), bool))


def make_demo(n=120, v=6.0, ref=None, agents=None, interaction=None, key="syn/000/1"):
    ref = ref if ref is not None else straight_ref()
    t = np.arange(n) * DT
    xy = np.c_[5.0 + v * t, np.zeros(n)]
    return Demonstration(key, "ID" if interaction else "NID", "syn", 0, 1, np.arange(n), xy, EGO_L, EGO_W,
                         ("W", "E"), (), ref, 11.18, agents if agents is not None else make_agents(None, n=n),
                         interaction)


def rectangles(xy, heading, length, width):
    """Shapely polygons of rectangles at positions (..., 2) and headings (...)."""
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    pts = xy[..., None, :] + np.stack([corners[:, 0] * c - corners[:, 1] * s, corners[:, 0] * s + corners[:, 1] * c], -1)
    return shapely.polygons(pts.reshape(-1, 4, 2))


def any_overlap(ss: SampleSet, agent_xy, agent_heading, length, width):
    """(K,) samples whose rectangle intersects the agent's rectangle at some frame (shapely, independent)."""
    K, N = ss.xy.shape[:2]
    ego = rectangles(ss.xy, ss.heading, EGO_L, EGO_W).reshape(K, N)
    other = rectangles(agent_xy, agent_heading, length, width)               # (N,)
    return shapely.intersects(ego, other[None]).any(1)


@pytest.fixture(scope="module")
def free_road():
    demo = make_demo()
    return demo, sample(demo, SamplerConfig(), rng=0)


def test_constant_speed_centre_line_is_a_sample(free_road):
    demo, ss = free_road
    init = demo.initial_state
    assert abs(init["a_lon"]) < 1e-6
    t = np.arange(demo.n) * DT
    truth = np.c_[init["xy"][0] + init["speed"] * t, np.zeros(demo.n)]
    err = np.abs(ss.xy - truth).max((1, 2))
    assert err.min() < 1e-3
    assert len(ss) >= 500


def test_samples_start_at_initial_state_and_respect_limits(free_road):
    demo, ss = free_road
    init, cfg = demo.initial_state, SamplerConfig().speed
    assert np.allclose(ss.xy[:, 0], init["xy"], atol=1e-9)
    assert np.allclose(ss.heading[:, 0], init["heading"], atol=1e-9)
    assert np.allclose(ss.speed[:, 0], init["speed"]) and np.allclose(ss.accel[:, 0], init["a_lon"])
    assert (ss.speed >= 0).all() and (ss.speed <= cfg.speed_limit_factor * demo.v_des + 1e-9).all()
    assert (ss.accel <= cfg.a_acc_max + 1e-9).all() and (ss.accel >= -cfg.a_dec_max - 1e-9).all()
    # the positions agree with the speed profiles (within the trapezoid rule and pure-pursuit curvature)
    step = np.hypot(*np.diff(ss.xy, axis=1).transpose(2, 0, 1)) / DT
    assert np.abs(step - 0.5 * (ss.speed[:, 1:] + ss.speed[:, :-1])).max() < 0.05
    # inside the road
    assert (np.abs(ss.xy[..., 1]) <= 1.75 - EGO_W / 2 + 0.25).all()
    # diverse: several paths, end points spread over the goal band (paper protocol) and different speed profiles
    assert len(np.unique(ss.path_index)) >= 5 and np.ptp(ss.xy[:, -1, 0]) > SamplerConfig().goal_tolerance
    # (the final speeds sit in the goal's +-1 m/s band, the profiles spread in mid-horizon)
    assert np.ptp(ss.speed[:, ss.speed.shape[1] // 2]) > 3.0
    assert set(ss.decision) == {"free"}


def test_curved_road_respects_lateral_acceleration():
    R = 20.0
    ang = np.arange(0, 200.0 / R, 1.0 / R)
    ref = ReferencePath(np.c_[R * np.sin(ang), R - R * np.cos(ang)], np.full(len(ang), 2.0), np.full(len(ang), 2.0))
    n, v = 100, 6.0
    t = np.arange(n) * DT
    xy = np.c_[R * np.sin(v * t / R), R - R * np.cos(v * t / R)]
    demo = Demonstration("syn/000/2", "NID", "syn", 0, 2, np.arange(n), xy, EGO_L, EGO_W, ("W", "E"), (), ref,
                         11.18, make_agents(None, n=n))
    cfg = SamplerConfig()
    ss = sample(demo, cfg, rng=1)
    assert len(ss) > 200
    # lateral acceleration from the positions: |v x a| / |v| by central differences
    vel = np.gradient(ss.xy, DT, axis=1)
    acc = np.gradient(vel, DT, axis=1)
    sp = np.hypot(vel[..., 0], vel[..., 1])
    lat = np.abs(vel[..., 0] * acc[..., 1] - vel[..., 1] * acc[..., 0]) / np.maximum(sp, 0.1)
    assert np.percentile(lat[:, 2:-2], 99.9) <= cfg.speed.a_lat_max * 1.1
    # the ring is followed: every sample stays within the road
    r = np.hypot(ss.xy[..., 0], ss.xy[..., 1] - R)
    assert (np.abs(r - R) < 2.0 - EGO_W / 2 + 0.3).all()


def test_parked_agent_removes_paths_and_no_sample_collides():
    n = 120
    ref = straight_ref(half=3.5)
    parked = np.tile([60.0, -2.2], (1, n, 1))
    demo = make_demo(n=n, ref=ref, agents=make_agents(parked, n=n))
    ss = sample(demo, SamplerConfig(), rng=0)
    assert len(ss) > 100
    hit = any_overlap(ss, parked[0], np.zeros(n), 4.5, 1.8)
    assert not hit.any()
    # paths through the parked car are gone: at its position every path keeps clear of it
    at = np.argmin(np.abs(ss.paths_xy[..., 0] - 60.0), axis=1)
    y_at = ss.paths_xy[np.arange(len(at)), at, 1]
    assert (y_at > -2.2 + 0.9 + 0.9).all()
    # ... while the lane on that side is used elsewhere (the search did offer it)
    away = np.abs(ss.paths_xy[..., 0] - 60.0) > 10.0
    assert (np.where(away, ss.paths_xy[..., 1], 0.0) < -0.9).any()
    # the sampler's own collision check agrees with shapely on hand-made overlapping trajectories
    obs = Agents(np.zeros(1, int), parked, np.zeros((1, n)), np.zeros((1, n)), np.array([4.5]), np.array([1.8]),
                 np.ones((1, n), bool))
    probe = np.broadcast_to(np.array([[60.0, -2.2 + 1.7]]), (n, 2))[None]
    assert collides(probe, np.zeros((1, n)), EGO_L, EGO_W, obs)[0]


def test_blocked_lane_stops_before_the_obstacle():
    n = 150
    parked = np.tile([60.0, 0.0], (1, n, 1))
    demo = make_demo(n=n, v=5.0, agents=make_agents(parked, n=n))
    # this demonstration drives through the parked car, so its goal is out of reach: free end
    ss = sample(demo, SamplerConfig(goal="free"), rng=0)
    assert len(ss) > 50
    assert not any_overlap(ss, parked[0], np.zeros(n), 4.5, 1.8).any()
    assert (ss.xy[..., 0] < 60.0 - 4.5).all()


def crossing_demo(n=120, v_other=8.0, t_arrive=6.5):
    """Ego drives +x at 6 m/s; the other crosses the conflict point (50, 0) driving +y, arriving at t_arrive."""
    t = np.arange(n) * DT
    conflict = np.array([50.0, 0.0])
    other_s = v_other * (t_arrive - t)
    other_xy = np.c_[np.full(n, 50.0), -other_s]
    inter = Interaction(other_id=100, other_xy=other_xy, other_length=4.5, other_width=1.8, conflict_xy=conflict,
                        ego_s0=45.0, other_s=other_s, ego_first=False)
    return make_demo(n=n, agents=make_agents(other_xy[None], n=n), interaction=inter), other_xy, other_s


def test_yield_samples_stay_out_of_the_zone_while_it_is_occupied():
    demo, other_xy, other_s = crossing_demo()
    cfg = SamplerConfig()
    ss = sample(demo, cfg, rng=0)
    tags = set(ss.decision)
    assert {"yield", "pass"} <= tags and tags <= {"yield", "pass"}
    assert set(ss.suggested_decision) == {"yield", "pass"}
    occupied = np.abs(other_s) <= 4.5 / 2 + cfg.interaction.zone_margin
    r_ego = EGO_L / 2 + cfg.interaction.zone_margin
    dist = np.hypot(*(ss.xy - demo.interaction.conflict_xy).transpose(2, 0, 1))     # (K, N)
    y = ss.decision == "yield"
    assert (dist[y][:, occupied] > r_ego).all()
    # pass samples have left the zone before the other vehicle arrives
    first = np.argmax(occupied)
    p = ss.decision == "pass"
    assert (ss.xy[p][:, first, 0] > 50.0 + r_ego).all()
    # and nothing overlaps the other vehicle (shapely)
    heading = np.full(demo.n, np.pi / 2)
    assert not any_overlap(ss, other_xy, heading, 4.5, 1.8).any()


def test_same_seed_same_samples_other_seed_differs():
    demo = make_demo(n=80)
    a, b, c = (sample(demo, SamplerConfig(), rng=s) for s in (3, 3, 4))
    assert a.xy.shape == b.xy.shape and np.array_equal(a.xy, b.xy) and np.array_equal(a.decision, b.decision)
    assert a.xy.shape != c.xy.shape or not np.array_equal(a.xy, c.xy)
    assert a.seed == 3 and a.config_hash == SamplerConfig().hash


def test_split_cache_and_pool(tmp_path):
    demos = [make_demo(n=60, v=v, key=f"syn/000/{i}") for i, v in enumerate((4.0, 7.0))]
    cfg = SamplerConfig(speed=SamplerConfig().speed.__class__(n_local=3))
    one = sample_split(demos, cfg, seed=5, workers=1, cache=tmp_path, progress=False)
    files = sorted(tmp_path.glob("*.npz"))
    assert len(files) == 2 and list(one) == [d.key for d in demos]
    again = sample_split(demos, cfg, seed=5, workers=2, cache=tmp_path, progress=False)   # from the cache
    assert all(np.array_equal(one[k].xy, again[k].xy) for k in one)
    pooled = sample_split(demos, cfg, seed=5, workers=2, cache=False, progress=False)
    assert all(np.array_equal(one[k].xy, pooled[k].xy) and pooled[k].seed == 5 for k in one)
    sample_split(demos, cfg.replace(speed={"n_local": 2}), seed=5, workers=1, cache=tmp_path, progress=False)
    sample_split(demos, cfg, seed=6, workers=1, cache=tmp_path, progress=False)
    assert len(list(tmp_path.glob("*.npz"))) == 6
    loaded = SampleSet.load(files[0])
    assert loaded.key in one and loaded.config_hash == cfg.hash


def test_config_overrides_and_errors(tmp_path):
    cfg = SamplerConfig().replace(paths={"f_threshold": 2.0}, speed={"cap_fractions": [0.5, 1.0]})
    assert cfg.paths.f_threshold == 2.0 and cfg.speed.cap_fractions == (0.5, 1.0)
    assert cfg.paths.w_repel == pytest.approx(1 / 3) and cfg.hash != SamplerConfig().hash
    assert SamplerConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="n_lokal"):
        SamplerConfig().replace(speed={"n_lokal": 3})
    bad = tmp_path / "bad.npz"
    bad.write_text("not an archive")
    with pytest.warns(CacheWarning, match="bad.npz"):
        assert SampleSet.load(bad) is None


def test_exact_rectangle_test_after_the_disks():
    from irl.sampler.collision import rectangles_overlap
    rng = np.random.default_rng(0)
    c1, c2 = rng.uniform(-4, 4, (2000, 2)), rng.uniform(-4, 4, (2000, 2))
    h1, h2 = rng.uniform(-np.pi, np.pi, (2, 2000))
    ours = rectangles_overlap(c1, h1, 4.5, 1.8, c2, h2, 4.0, 2.0)
    ref = shapely.intersects(rectangles(c1, h1, 4.5, 1.8), rectangles(c2, h2, 4.0, 2.0))
    assert np.array_equal(ours, ref) and 0.1 < ours.mean() < 0.9


def _random_knots(seed: int, n: int = 121):
    """Knots (6, J) of profiles that all start at 5 m/s and 0.3 m/s^2, and the rng that drew them."""
    from irl.sampler.speed import knot_times
    kt = knot_times(n, 2.5)
    rng = np.random.default_rng(seed)
    kv = np.c_[np.full(6, 5.0), rng.uniform(2, 9, (6, len(kt) - 1))]
    ka = np.c_[np.full(6, 0.3), rng.uniform(-1, 1, (6, len(kt) - 1))]
    return n, kt, kv, ka, rng


def test_steer_to_goal_reaches_the_distance_and_keeps_the_initial_state():
    from irl.sampler.speed import hermite_profiles, steer_to_goal
    n, kt, kv, ka, rng = _random_knots(0)
    goal = rng.uniform(40, 90, 6)
    kv2, ka2 = steer_to_goal(kt, kv, ka, n, goal)
    v, a = hermite_profiles(kt, kv2, ka2, n)
    travelled = 0.5 * DT * (v[:, 1:] + v[:, :-1]).sum(1)
    assert np.allclose(travelled, goal, atol=1e-9)
    assert np.allclose(v[:, 0], 5.0) and np.allclose(a[:, 0], 0.3)


def test_steer_to_goal_state_reaches_the_distance_and_the_end_speed_and_keeps_the_initial_state():
    from irl.sampler.speed import hermite_profiles, steer_to_goal_state
    n, kt, kv, ka, rng = _random_knots(1)
    goal, end_speed = rng.uniform(40, 90, 6), rng.uniform(2, 9, 6)
    kv2, ka2 = steer_to_goal_state(kt, kv, ka, n, goal, end_speed)
    v, a = hermite_profiles(kt, kv2, ka2, n)
    travelled = 0.5 * DT * (v[:, 1:] + v[:, :-1]).sum(1)
    assert np.allclose(travelled, goal, atol=1e-9) and np.allclose(v[:, -1], end_speed, atol=1e-9)
    assert np.allclose(v[:, 0], 5.0) and np.allclose(a[:, 0], 0.3) and np.allclose(a[:, -1], ka[:, -1])


def test_goal_speed_band_holds_on_every_sample(free_road):
    demo, _ = free_road
    cfg = SamplerConfig(goal_speed_tolerance=0.5)
    ss = sample(demo, cfg, rng=0)
    v_end = demo.kin.speed[-1]
    assert len(ss) >= 100 and np.abs(ss.speed[:, -1] - v_end).max() <= 0.5 + 1e-3
    assert np.ptp(ss.speed[:, -1]) > 0.5   # spread over the band
    free = sample(demo, SamplerConfig(goal_speed_tolerance=None), rng=0)
    assert np.abs(free.speed[:, -1] - v_end).max() > 2.0 and cfg.hash != free.config_hash
    with pytest.raises(ValueError, match="goal_speed_tolerance"):
        SamplerConfig(goal_speed_tolerance=-1.0)


@pytest.mark.parametrize("tolerance", [1.0, 2.5])
def test_goal_conditioned_samples_end_at_the_demonstrations_station(free_road, tolerance):
    demo, _ = free_road
    goal = demo.reference.project(demo.kin.xy[-1:])[0][0]
    ss = sample(demo, SamplerConfig(goal="station", goal_tolerance=tolerance), rng=0)
    end = demo.reference.project(ss.xy[:, -1])[0]
    assert len(ss) >= 300 and np.abs(end - goal).max() <= tolerance + 0.05
    assert np.ptp(end) > tolerance   # spread over the band, not all on one point
    free = sample(demo, SamplerConfig(goal="free"), rng=0)
    assert np.abs(demo.reference.project(free.xy[:, -1])[0] - goal).max() > 5 * tolerance
    assert SamplerConfig(goal="free").hash != SamplerConfig().hash   # the protocol is part of the cache key
    with pytest.raises(ValueError, match="goal"):
        SamplerConfig(goal="somewhere")


def test_goal_band_edges_puts_every_perturbed_sample_on_an_edge_of_the_band(free_road):
    demo, _ = free_road
    goal = demo.reference.project(demo.kin.xy[-1:])[0][0]
    ss = sample(demo, SamplerConfig(goal_tolerance=1.0, goal_band="edges"), rng=0)
    offset = demo.reference.project(ss.xy[:, -1])[0] - goal
    on_goal, on_edge = np.abs(offset) <= 0.05, np.abs(np.abs(offset) - 1.0) <= 0.05
    assert len(ss) >= 300 and (on_goal | on_edge).all()
    # the unperturbed sample of each suggestion on the goal, the others on both edges
    assert on_edge.mean() > 0.5 and (offset > 0.9).any() and (offset < -0.9).any()
    assert SamplerConfig(goal_band="edges").hash != SamplerConfig(goal_band="uniform").hash
    with pytest.raises(ValueError, match="goal_band"):
        SamplerConfig(goal_band="middle")


def test_interactive_demonstrations_have_their_own_station_band(free_road):
    demo, _ = free_road   # not interactive: interaction_goal_tolerance leaves its set as it is
    same = [sample(demo, SamplerConfig(interaction_goal_tolerance=t), rng=0) for t in (None, 0.25)]
    assert np.array_equal(same[0].xy, same[1].xy)
    inter, _, _ = crossing_demo()
    goal = inter.reference.project(inter.kin.xy[-1:])[0][0]
    ends = {}
    for tol in (None, 0.5):
        cfg = SamplerConfig(goal_tolerance=1.0, goal_band="edges", interaction_goal_tolerance=tol)
        assert cfg.goal_tolerance_of(True) == (tol or 1.0) and cfg.goal_tolerance_of(False) == 1.0
        ends[tol] = np.abs(inter.reference.project(sample(inter, cfg, rng=0).xy[:, -1])[0] - goal)
    assert ends[None].max() > 0.9 and ends[0.5].max() <= 0.5 + 0.05 and (ends[0.5] > 0.45).mean() > 0.5
    with pytest.raises(ValueError, match="interaction_goal_tolerance"):
        SamplerConfig(interaction_goal_tolerance=0.0)
