"""The NID rule's routes: the main road across the roundabout, chosen by approach and by the free drives on it,
never by the arms' names; explicit routes still work and bad ones are refused."""
from __future__ import annotations

import json

import pytest

from irl.data.demonstrations import NIDRules, load_demonstrations, nid_routes
from roundabout_env.dataset import InteractionDataset
from roundabout_env.scenario import load_scenario
from roundabout_env.synthetic import (DEFAULT_SEED, SYNTHETIC_SCENARIO, TWO_LANE_CONFIG, TWO_LANE_DURATION,
                                      TWO_LANE_SCENARIO, SyntheticConfig, default_root, make_synthetic_dataset,
                                      simulate_traffic)
from roundabout_env.synthetic.truth import nid_vehicles

# N <-> S carries the through traffic, W and E mostly turn: the main road is N <-> S although W <-> E is
# just as opposite (turn shares per arm E, N, W, S: right, straight, left)
NORTH_SOUTH = SyntheticConfig(arrival_rates=(0.1, 0.14, 0.1, 0.14),
                              turn_shares=((0.55, 0.3, 0.15), (0.2, 0.7, 0.1), (0.55, 0.3, 0.15), (0.2, 0.7, 0.1)))


@pytest.fixture(scope="module")
def north_south(tmp_path_factory):
    root = make_synthetic_dataset(tmp_path_factory.mktemp("ns"), seed=1, duration=150.0, config=NORTH_SOUTH)
    return load_scenario(InteractionDataset(root), SYNTHETIC_SCENARIO, progress=False)


@pytest.fixture(scope="module")
def default():
    return load_scenario(InteractionDataset(default_root()), SYNTHETIC_SCENARIO, progress=False)


@pytest.fixture(scope="module")
def two_lane():
    return load_scenario(InteractionDataset(default_root()), TWO_LANE_SCENARIO, progress=False)


def _road(choice, direction):
    return next(c for c in choice.candidates if direction in c["directions"])


def test_the_main_road_is_the_road_across_with_the_most_free_drives(default, north_south):
    for sc, main, other in ((default, {("W", "E"), ("E", "W")}, "N->S"),
                            (north_south, {("N", "S"), ("S", "N")}, "W->E")):
        choice, drives = nid_routes(sc)
        assert choice.rule == "main road" and set(choice.routes) == main
        assert len(choice.candidates) == 2                  # the two roads across a four-arm roundabout
        chosen = _road(choice, "->".join(sorted(main)[0]))
        assert chosen["free_drives"] > _road(choice, other)["free_drives"] > 0
        assert chosen["free_drives"] == len(drives) == sum(chosen["routes"].values())
        assert {d.route for d in load_demonstrations(sc, sc.name, "NID", progress=False).demos} == main


def test_the_roads_across_come_from_the_map_geometry_not_from_labels(default):
    roads = default.map.opposite_roads(30.0)
    assert [set(r.directions) for r in roads] == [{("E", "W"), ("W", "E")}, {("N", "S"), ("S", "N")}]
    assert all(r.opposition_deg > 170 for r in roads)
    assert default.map.opposite_roads(1.0) == []           # no two arms lie within 1 degree of straight across


def test_lanes_of_one_approach_count_together_and_match_the_generator(two_lane):
    choice, _ = nid_routes(two_lane)
    assert set(choice.routes) == {(a, b) for e, x in (("W", "E"), ("E", "W"))
                                  for a in (e, e + "2") for b in (x, x + "2")}
    road = _road(choice, "W->E")
    assert road["free_drives"] > road["routes"]["W->E"] + road["routes"]["E->W"]   # the second lanes add drives
    demos = load_demonstrations(two_lane, TWO_LANE_SCENARIO, "NID", progress=False).demos
    sim = simulate_traffic(DEFAULT_SEED + 2, TWO_LANE_DURATION, TWO_LANE_CONFIG)
    true = {sim.track_ids()[v] for v in nid_vehicles(sim)}
    found = {d.track_id for d in demos}
    assert len(true) >= 5 and true <= found and len(true & found) >= 0.9 * len(found)
    for d in demos:                                      # each drive follows its own lanes, changes included
        assert d.lanelets[0] in {c[0] for c in two_lane.map.entries.values()}
        assert d.lanelets[-1] in {c[-1] for c in two_lane.map.exits.values()}


def test_explicit_routes_are_kept_as_given(default, two_lane):
    rules = NIDRules(routes=[["W", "E"]])
    choice, _ = nid_routes(default, rules)
    assert choice.rule == "explicit" and choice.routes == (("W", "E"),)
    demos = load_demonstrations(default, SYNTHETIC_SCENARIO, "NID", rules=rules, progress=False).demos
    assert demos and {d.route for d in demos} == {("W", "E")}
    # a route that exists only with a lane change (second entry lane, inner ring lane, first exit lane)
    _, main = nid_routes(two_lane)
    _, drives = nid_routes(two_lane, NIDRules(routes=(("E2", "W"),)))
    assert drives and [d[1].track_id for d in drives] == [d[1].track_id for d in main if d[2] == ("E2", "W")]


def test_the_summary_names_the_routes_and_the_counts_per_road(tmp_path, capsys):
    from irl.cli import main
    out = tmp_path / "summary.json"
    assert main(["data", "summary", "--scenario", SYNTHETIC_SCENARIO, "--json", str(out), "--quiet"]) == 0
    nid = json.loads(out.read_text())["scenarios"][SYNTHETIC_SCENARIO]["NID"]
    choice = nid["route_choice"]
    assert choice["rule"] == "main road" and set(choice["routes"]) == {"W->E", "E->W"}
    assert [set(c["directions"]) for c in choice["candidates"]] == [{"E->W", "W->E"}, {"N->S", "S->N"}]
    assert choice["candidates"][0]["free_drives"] == nid["count"] > choice["candidates"][1]["free_drives"]
    text = capsys.readouterr().out
    assert "routes (main road" in text and f"E->W / W->E {nid['count']} free of" in text


@pytest.mark.parametrize("routes,named", [((("W", "X"),), "('W', 'X')"), ("WE", "'WE'"), (("WE", "EW"), "('WE', 'EW')"),
                                          ((("W", "E", "N"),), "('W', 'E', 'N')"), ((), "got ()")])
def test_bad_routes_are_refused_with_a_clear_error(default, routes, named):
    with pytest.raises(ValueError, match="NIDRules.routes") as err:
        nid_routes(default, NIDRules(routes=routes))
    assert named in str(err.value)


def test_on_sr_the_main_road_is_west_east_although_north_south_is_more_opposite(sr_scenario):
    choice, drives = nid_routes(sr_scenario)
    assert set(choice.routes) == {("W", "E"), ("E", "W")} and len(drives) == 113
    we, ns = _road(choice, "W->E"), _road(choice, "N->S")
    assert ns["opposition_deg"] > we["opposition_deg"] and ns["free_drives"] < we["free_drives"] == 113
