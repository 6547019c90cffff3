"""The synthetic INTERACTION-format roundabout: map topology, track file format, traffic sanity, caching."""
from __future__ import annotations

import multiprocessing

import lanelet2
import numpy as np
import pandas as pd
import pytest

from roundabout_env.dataset import InteractionDataset, read_tracks
from roundabout_env.synthetic import (ARMS, GENERATOR_VERSION, SYNTHETIC_SCENARIO, RoundaboutGeometry,
                                      SyntheticConfig, default_root, make_synthetic_dataset, simulate_traffic)
from roundabout_env.synthetic.map import projector, write_map
from roundabout_env.synthetic.routes import DS
from roundabout_env.synthetic.traffic import CSV_HEADER, MOVING_SPEED, track_table
from roundabout_env.synthetic.truth import interaction_pairs, nid_vehicles

CFG = SyntheticConfig()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("synth"), seed=0, duration=300.0)


@pytest.fixture(scope="module")
def lmap(dataset):
    path = dataset / "maps" / f"{SYNTHETIC_SCENARIO}.osm"
    m = lanelet2.io.load(str(path), projector())
    rules = lanelet2.traffic_rules.create(lanelet2.traffic_rules.Locations.Germany,
                                          lanelet2.traffic_rules.Participants.Vehicle)
    return m, lanelet2.routing.RoutingGraph(m, rules), rules


@pytest.fixture(scope="module")
def names():
    # lanelet ids are assigned in the geometry's order, so a rewrite gives the same ids
    geometry = RoundaboutGeometry(CFG)
    return {name: k for k, name in enumerate(geometry.lanelets)}, geometry


@pytest.fixture(scope="module")
def sim():
    return simulate_traffic(seed=0, duration=300.0)


def _ids(tmp_path):
    return write_map(tmp_path / "m.osm", RoundaboutGeometry(CFG))


# ---------------------------------------------------------------- map

def test_routing_graph_is_valid_and_topology_is_a_roundabout(lmap, tmp_path):
    m, graph, rules = lmap
    ids = _ids(tmp_path)
    ll = {name: m.laneletLayer[i] for name, i in ids.items()}
    name_of = {i: n for n, i in ids.items()}
    assert graph.checkValidity() == []
    assert len(m.laneletLayer) == 12 + 4 * 6
    follow = lambda n: sorted(name_of[x.id] for x in graph.following(ll[n]))
    previous = lambda n: sorted(name_of[x.id] for x in graph.previous(ll[n]))
    for k, arm in enumerate(ARMS):
        nxt = ARMS[(k + 1) % 4]
        assert follow(f"{arm}_entry_1") == [f"{arm}_entry_2"]
        assert follow(f"{arm}_entry_2") == [f"{arm}_entry_3"]
        assert follow(f"{arm}_entry_3") == [f"{arm}_ring_merge"]        # the entry flows into the merge lanelet
        assert previous(f"{arm}_ring_merge") == sorted([f"{arm}_entry_3", f"{arm}_ring_merge_in"])
        assert follow(f"{arm}_ring_merge") == sorted([f"{nxt}_exit_1", f"{nxt}_ring_before"])   # diverge
        assert previous(f"{arm}_entry_1") == [] and follow(f"{arm}_exit_3") == []
        assert rules.speedLimit(ll[f"{arm}_entry_1"]).speedLimit == pytest.approx(11.176 * 3.6, abs=0.01)
    # the ring is one anticlockwise cycle of 12 lanelets
    ring = [n for n in ids if "_ring_" in n]
    cur, seen = "E_ring_before", []
    for _ in range(len(ring)):
        seen.append(cur)
        cur = next(n for n in follow(cur) if "_ring_" in n)
    assert cur == "E_ring_before" and sorted(seen) == sorted(ring)
    c = np.array([[p.x, p.y] for n in ring for p in ll[n].centerline])
    r = np.hypot(c[:, 0] - 1000.0, c[:, 1] - 1000.0)
    assert np.allclose(r, CFG.ring_radius, atol=0.05)
    ang = np.unwrap(np.arctan2(*(np.array([[p.y - 1000, p.x - 1000] for p in ll["E_ring_before"].centerline]).T)))
    assert np.all(np.diff(ang) > 0)                                     # anticlockwise
    # every entry reaches every other exit
    for a in ARMS:
        for b in ARMS:
            if a != b:
                path = graph.shortestPath(ll[f"{a}_entry_1"], ll[f"{b}_exit_3"])
                assert path is not None, f"{a} -> {b}"
    for name in ids:
        assert rules.speedLimit(ll[name]).speedLimit == pytest.approx(40.2336, abs=1e-3)


def test_right_of_way_and_tags(lmap, tmp_path):
    m, _, _ = lmap
    ids = _ids(tmp_path)
    for arm in ARMS:
        yielding = m.laneletLayer[ids[f"{arm}_entry_3"]]
        priority = m.laneletLayer[ids[f"{arm}_ring_merge_in"]]
        row = [r for r in yielding.regulatoryElements if r.attributes["subtype"] == "right_of_way"]
        assert len(row) == 1
        assert [x.id for x in row[0].yieldLanelets()] == [yielding.id]
        assert [x.id for x in row[0].rightOfWayLanelets()] == [priority.id]
    for ll in m.laneletLayer:
        attrs = ll.attributes
        assert (attrs["type"], attrs["subtype"], attrs["location"], attrs["one_way"]) == ("lanelet", "road", "urban", "yes")
        signs = [r.attributes["sign_type"] for r in ll.regulatoryElements if r.attributes["subtype"] == "speed_limit"]
        assert signs == ["25mph"]
        for b in (ll.leftBound, ll.rightBound):
            assert b.attributes["type"] in ("curbstone", "line_thin", "virtual")


def test_map_is_placed_like_the_real_maps_and_entries_join_tangentially(names):
    _, g = names
    pts = np.vstack([l.centre for l in g.lanelets.values()])
    assert np.all(np.abs(pts - 1000.0) < 80.0)
    for arm in ARMS:
        chain = [g.lanelets[n] for n in g.entry_chain(arm)]
        assert 50.0 <= sum(l.length for l in chain) <= 60.0
        e, m = g.lanelets[f"{arm}_entry_3"].centre, g.lanelets[f"{arm}_ring_merge"].centre
        assert np.allclose(e[-1], m[0], atol=1e-9)
        h = lambda a, b: np.arctan2(b[1] - a[1], b[0] - a[0])
        turn = np.angle(np.exp(1j * (h(e[-2], e[-1]) - h(m[0], m[1]))))
        assert abs(turn) < np.radians(12)        # one sampling step of the two arcs apart: the tangents agree


def test_route_centrelines_have_continuous_curvature(sim):
    for r in sim.routes.routes:
        assert np.abs(np.diff(r.curvature)).max() < 0.01       # per 0.25 m
        assert np.abs(r.curvature).max() < 1 / 12.0


# ---------------------------------------------------------------- track file

def test_csv_is_interaction_format(dataset):
    path = dataset / "recorded_trackfiles" / SYNTHETIC_SCENARIO / "vehicle_tracks_000.csv"
    text = path.read_text()
    assert text.splitlines()[0] == CSV_HEADER
    df = pd.read_csv(path)
    assert (df.agent_type == "car").all()
    assert (df.timestamp_ms == df.frame_id * 100).all()
    assert df.track_id.min() == 1 and sorted(df.track_id.unique()) == list(range(1, df.track_id.max() + 1))
    assert df[["track_id", "frame_id"]].equals(df[["track_id", "frame_id"]].sort_values(["track_id", "frame_id"]))
    for _, g in df.groupby("track_id"):
        assert (np.diff(g.frame_id) == 1).all()
        assert g.length.nunique() == 1 and g.width.nunique() == 1
        xy = g[["x", "y"]].to_numpy()
        vel = np.diff(xy, axis=0) / 0.1
        assert np.allclose(g[["vx", "vy"]].to_numpy()[:-1], vel, atol=1.5e-3)   # forward difference
        speed = np.hypot(*vel.T)
        psi = g.psi_rad.to_numpy()[:-1]
        moving = speed > MOVING_SPEED
        assert np.allclose(np.angle(np.exp(1j * (psi[moving] - np.arctan2(vel[moving, 1], vel[moving, 0])))), 0, atol=2e-3)
        still = np.flatnonzero(~moving)
        still = still[still > 0]
        assert np.allclose(psi[still], psi[still - 1], atol=1e-3) or len(still) == 0
    assert np.allclose(df.x * 1000, np.round(df.x * 1000), atol=1e-6)             # millimetres
    assert df.length.between(4.0, 5.0).all() and df.width.between(1.7, 2.0).all()
    tracks = read_tracks(path)
    assert len(tracks) == df.track_id.nunique()
    ds = InteractionDataset(dataset)
    assert ds.scenarios == [SYNTHETIC_SCENARIO]
    assert len(ds.track_files(SYNTHETIC_SCENARIO)) == 1


def test_deterministic_and_fast(tmp_path):
    import time
    t0 = time.perf_counter()
    a = make_synthetic_dataset(tmp_path / "a", seed=3, duration=60.0)
    elapsed = time.perf_counter() - t0
    b = make_synthetic_dataset(tmp_path / "b", seed=3, duration=60.0)
    c = make_synthetic_dataset(tmp_path / "c", seed=4, duration=60.0)
    rel = [f"maps/{SYNTHETIC_SCENARIO}.osm", f"recorded_trackfiles/{SYNTHETIC_SCENARIO}/vehicle_tracks_000.csv"]
    for r in rel:
        assert (a / r).read_bytes() == (b / r).read_bytes()
    assert (a / rel[1]).read_bytes() != (c / rel[1]).read_bytes()
    assert (a / rel[0]).read_bytes() == (c / rel[0]).read_bytes()
    assert elapsed < 5.0


# ---------------------------------------------------------------- traffic

def _boxes(tab):
    """Corners (n, 4, 2) of the vehicles' rectangles."""
    c, s = np.cos(tab[:, 6]), np.sin(tab[:, 6])
    fwd = np.c_[c, s] * (tab[:, 7:8] / 2)
    left = np.c_[-s, c] * (tab[:, 8:9] / 2)
    ctr = tab[:, 2:4]
    return np.stack([ctr + fwd + left, ctr + fwd - left, ctr - fwd - left, ctr - fwd + left], 1)


def _overlap(A, B):
    """Separating-axis test of rectangle pairs (P, 4, 2) x (P, 4, 2) -> (P,) bool."""
    sep = np.zeros(len(A), bool)
    for P in (A, B):
        for k in range(2):
            axis = P[:, k + 1] - P[:, k]
            axis = axis / np.linalg.norm(axis, axis=1, keepdims=True)
            pa, pb = np.einsum("pcd,pd->pc", A, axis), np.einsum("pcd,pd->pc", B, axis)
            sep |= (pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1))
    return ~sep


def test_no_collisions(sim):
    tab = track_table(sim)
    order = np.lexsort((tab[:, 0], tab[:, 1]))
    tab = tab[order]
    fr = tab[:, 1].astype(int)
    cuts = np.flatnonzero(np.diff(fr)) + 1
    ia, ib = [], []
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(fr)]):
        i, j = np.triu_indices(hi - lo, 1)
        ia.append(lo + i), ib.append(lo + j)
    ia, ib = np.concatenate(ia), np.concatenate(ib)
    dist = np.hypot(*(tab[ia, 2:4] - tab[ib, 2:4]).T)
    assert dist.min() > 2.0
    near = dist < 6.0
    boxes = _boxes(tab)
    hit = _overlap(boxes[ia[near]], boxes[ib[near]])
    assert not hit.any(), f"{hit.sum()} overlapping pairs, first tracks {tab[ia[near][hit][:1], 0]}, {tab[ib[near][hit][:1], 0]}"


def test_vehicles_enter_and_leave_at_the_outer_ends(sim):
    g = sim.routes.geometry
    for v in range(len(sim.s)):
        r = sim.routes.routes[sim.drivers.route[v]]
        xy = sim.positions(v)
        start = g.lanelets[f"{r.entry}_entry_1"].centre[0]
        assert np.hypot(*(xy[0] - start)) < 2.0
        if sim.finished[v]:
            end = g.lanelets[f"{r.exit}_exit_3"].centre[-1]
            assert np.hypot(*(xy[-1] - end)) < 2.0
    assert sim.finished.mean() > 0.8


def test_speeds_accelerations_and_yielding_are_plausible(sim):
    tab = track_table(sim)
    speed = np.hypot(tab[:, 4], tab[:, 5])
    assert speed.max() < 11.2                       # desired speeds are 8-11 m/s
    assert np.median(speed[speed > 0.2]) > 4.0
    slowed = sum(1 for s in sim.s if len(s) > 2 and np.diff(s).min() < 0.2)
    assert slowed >= 5                              # drivers sometimes have to yield (below 2 m/s)
    for v in range(len(sim.s)):
        s = sim.s[v]
        if len(s) < 3:
            continue
        a = np.diff(s, 2) / 0.01
        assert a.max() <= sim.drivers.a[v] + 1e-6 and a.min() >= -CFG.max_decel - 1e-6
        r = sim.routes.routes[sim.drivers.route[v]]
        kappa = np.interp(s, np.arange(len(r.curvature)) * DS, np.abs(r.curvature))
        lat = (np.gradient(s) / 0.1) ** 2 * kappa
        assert lat.max() <= 1.05 * sim.drivers.a_lat[v]          # the driver's lateral acceleration limit


def test_enough_demonstrations_for_the_project(sim):
    nid = nid_vehicles(sim)
    pairs = interaction_pairs(sim)
    assert len(nid) >= 20
    assert len(pairs) >= 20
    assert {sim.routes.routes[sim.drivers.route[v]].entry for v in nid} == {"W", "E"}
    for p in pairs:
        assert sim.routes.routes[sim.drivers.route[p.ego]].entry == p.merge_arm
        assert abs(p.ego_arrival - p.other_arrival) <= 2.0 and p.window >= 2.0 - 1e-9


# ---------------------------------------------------------------- cache and config

def test_default_root_is_cached_and_versioned(tmp_path, monkeypatch):
    monkeypatch.setenv("SMIRL_CACHE", str(tmp_path / "cache"))
    root = default_root()
    assert root.parent == tmp_path / "cache"
    assert f"v{GENERATOR_VERSION}" in root.name and "seed0" in root.name
    csv = root / "recorded_trackfiles" / SYNTHETIC_SCENARIO / "vehicle_tracks_000.csv"
    stamp = csv.stat().st_mtime_ns
    assert default_root() == root and csv.stat().st_mtime_ns == stamp
    assert [p.name for p in (tmp_path / "cache").iterdir()] == [root.name]     # no temporary folders left


def test_config_errors_name_the_value():
    with pytest.raises(ValueError, match="ring_radius"):
        SyntheticConfig(ring_radius=1.0)
    with pytest.raises(ValueError, match="desired_speed"):
        SyntheticConfig(desired_speed=(10.0, 8.0))
    with pytest.raises(ValueError, match="U-turn"):
        RoundaboutGeometry(CFG).route("E", "E")
    with pytest.raises(ValueError, match="duration"):
        simulate_traffic(duration=0.0)


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork for the daemon")
def test_scenarios_are_made_one_after_another_inside_a_daemonic_worker(tmp_path):
    # SB3's SubprocVecEnv workers are daemonic (no children allowed) and make the env, which may generate
    # the synthetic data on an empty cache
    ctx = multiprocessing.get_context("fork")

    def make_in_daemon(queue):
        import roundabout_env.synthetic as syn
        syn.make_synthetic_dataset = lambda root, name: (root / name).mkdir()
        try:
            syn._make_scenarios(tmp_path, [{"name": "a"}, {"name": "b"}])
            queue.put("made")
        except BaseException as e:
            queue.put(repr(e))

    queue = ctx.Queue()
    worker = ctx.Process(target=make_in_daemon, args=(queue,), daemon=True)
    worker.start()
    worker.join(60)
    assert queue.get(timeout=5) == "made"
    assert (tmp_path / "a").is_dir() and (tmp_path / "b").is_dir()
