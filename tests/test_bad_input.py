"""Bad input is refused up front with a clear error (DataError / ValueError naming the file, option or
value), or gives a correct result; never another exception, never NaN. Property tests feed random
malformed CSV cells and reward files; each case of issue 8 has its own test too."""
from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from roundabout_env.dataset import COLUMNS, read_tracks
from roundabout_env.errors import DataError, DataWarning

from irl.cli import main
from irl.model.reward import PAPER_FEATURES, LinearReward

PROPERTY = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


# --- track CSVs ----------------------------------------------------------------------------------

def csv_rows(n_tracks=2, frames=6):
    rows = []
    for tid in range(1, n_tracks + 1):
        for k in range(frames):
            rows.append({"track_id": tid, "frame_id": k + 1, "timestamp_ms": 100 * (k + 1), "agent_type": "car",
                         "x": 10.0 * tid + 1.5 * k, "y": 2.0 * tid, "vx": 15.0, "vy": 0.0, "psi_rad": 0.0,
                         "length": 4.5, "width": 1.8})
    return rows


def write_csv(path: Path, rows) -> Path:
    lines = [",".join(COLUMNS)] + [",".join(str(r[c]) for c in COLUMNS) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def refused(path: Path, match: str, rows=None):
    with pytest.raises(DataError, match=match) as e:
        read_tracks(path if rows is None else write_csv(path, rows))
    assert str(path) in str(e.value)
    return str(e.value)


cell_values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 6, 10 ** 20),
                        st.sampled_from(["", "abc", "1e300", "-inf", "inf", "nan", "0x10", "1,5", "--1"]),
                        st.text(max_size=4))


@PROPERTY
@given(row=st.integers(0, 11), col=st.sampled_from([c for c in COLUMNS if c != "agent_type"]), value=cell_values)
def test_random_malformed_cell_is_refused_or_read_correctly(tmp_path, row, col, value):
    rows = csv_rows()
    rows[row][col] = value
    path = write_csv(tmp_path / "vehicle_tracks_000.csv", rows)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DataWarning)
            tracks = read_tracks(path)
    except DataError as e:
        assert str(path) in str(e)
        return
    for t in tracks:   # what is accepted is sane
        assert len(t) >= 2 and np.isfinite(t.xy).all() and np.abs(t.xy).max() <= 1e6
        assert np.isfinite(t.vxy).all() and np.isfinite(t.psi).all()
        assert 0 < t.length <= 100 and 0 < t.width <= 100
        assert (np.diff(t.frames) == 1).all() and np.isfinite(t.kin.speed).all()


@pytest.mark.parametrize("col,value,match", [
    ("x", "inf", "'x' value inf"), ("y", "1e300", "'y' value 1e[+]?300"), ("x", "nan", "'x'"),
    ("length", "-4.5", "'length'"), ("width", "0", "'width'"), ("frame_id", "2.5", "'frame_id' must be"),
    ("track_id", "1.5", "'track_id' must be"), ("vx", "1e9", "'vx'"),
])
def test_each_bad_value_is_refused_with_file_and_row(tmp_path, col, value, match):
    rows = csv_rows()
    rows[3][col] = value
    msg = refused(tmp_path / "vehicle_tracks_000.csv", match, rows)
    assert "row 5" in msg   # the header is row 1


def test_header_only_csv_is_refused(tmp_path):
    refused(tmp_path / "vehicle_tracks_000.csv", "no rows", rows=[])


def test_non_monotonic_timestamps_are_refused(tmp_path):
    rows = csv_rows()
    rows[2]["timestamp_ms"], rows[3]["timestamp_ms"] = rows[3]["timestamp_ms"], rows[2]["timestamp_ms"]
    refused(tmp_path / "vehicle_tracks_000.csv", "timestamp_ms does not increase", rows)


def test_single_frame_tracks_are_skipped_and_counted(tmp_path):
    rows = csv_rows() + [dict(csv_rows(1, 1)[0], track_id=7), dict(csv_rows(1, 1)[0], track_id=9)]
    with pytest.warns(DataWarning, match=r"skipped 2 track\(s\) with a single frame \(track ids 7, 9\)"):
        tracks = read_tracks(write_csv(tmp_path / "vehicle_tracks_000.csv", rows))
    assert [t.track_id for t in tracks] == [1, 2]


def test_tracks_far_off_the_map_do_not_follow_the_graph():
    from dataclasses import replace
    from roundabout_env.matching import MapMatcher
    from roundabout_env.roadmap import RoadMap
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    root = default_root()
    matcher = MapMatcher(RoadMap.load(root / "maps" / f"{SYNTHETIC_SCENARIO}.osm"))
    tracks = read_tracks(root / "recorded_trackfiles" / SYNTHETIC_SCENARIO / "vehicle_tracks_000.csv")[:6]
    on = matcher.match(tracks)
    assert sum(m.follows_graph for m in on) >= 4
    moved = [replace(t, xy=t.xy + [500.0, 0.0]) for t in tracks]
    assert not any(m.follows_graph or m.route for m in matcher.match(moved))
    one = [replace(tracks[0], xy=np.where(np.arange(len(tracks[0]))[:, None] == 5, tracks[0].xy + 50.0, tracks[0].xy))]
    assert not matcher.match(one)[0].follows_graph   # one position 70 m away is enough


# --- reward files --------------------------------------------------------------------------------

def reward_file(tmp_path, **over) -> Path:
    data = {"format_version": 1, "features": ["a_lon", "j_lon"], "theta": [1.0, 0.5], "scales": [2.0, 3.0],
            "metadata": {}}
    data.update(over)
    p = tmp_path / "reward.json"
    p.write_text(json.dumps(data))
    return p


@pytest.mark.parametrize("over,match", [
    ({"theta": [[1.0], [0.5]]}, "flat list of numbers"), ({"theta": ["1", 0.5]}, "flat list of numbers"),
    ({"theta": [True, 0.5]}, "flat list of numbers"), ({"features": [], "theta": [], "scales": []}, "empty"),
    ({"theta": [0.0, 0.0]}, "all zeros"), ({"theta": [1e308, 1.0]}, "theta"), ({"scales": [1e-320, 1.0]}, "scales"),
    ({"theta": [1.0]}, "1 values for 2 features"), ({"scales": [2.0, None]}, "flat list"),
])
def test_bad_reward_files_are_refused_naming_the_file(tmp_path, over, match):
    p = reward_file(tmp_path, **over)
    with pytest.raises(DataError, match=match) as e:
        LinearReward.load(p)
    assert str(p) in str(e.value) and "np.float64" not in str(e.value)


def test_non_finite_values_print_plainly(tmp_path):
    p = tmp_path / "r.json"
    p.write_text('{"format_version": 1, "features": ["a_lon"], "theta": [NaN], "scales": [1.0], "metadata": {}}')
    with pytest.raises(DataError, match=r"found \[NaN\]") as e:
        LinearReward.load(p)
    assert "np.float64" not in str(e.value)
    with pytest.raises(ValueError) as e:
        LinearReward(("a_lon",), (float("nan"),), (1.0,))
    assert "np.float64" not in str(e.value)


numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 30, 10 ** 30),
                    st.booleans(), st.text(max_size=3), st.none(), st.lists(st.floats(), max_size=2))


@PROPERTY
@given(names=st.lists(st.sampled_from(PAPER_FEATURES + ("bogus",)), max_size=6, unique=True),
       theta=st.lists(numbers, max_size=6), scales=st.lists(numbers, max_size=6),
       f=st.lists(st.floats(0, 10), min_size=6, max_size=6))
def test_random_reward_files_load_sanely_or_are_refused(tmp_path, names, theta, scales, f):
    p = reward_file(tmp_path, features=names, theta=theta, scales=scales)
    try:
        r = LinearReward.load(p)
    except DataError as e:
        assert str(p) in str(e)
        return
    value = float(r(np.asarray(f[:r.n_features])))
    assert math.isfinite(value) and value <= 0 and any(t > 0 for t in r.theta)


# --- the command line: refused before any work, with the option named ----------------------------

def _err(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("smirl: error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


def test_output_paths_are_checked_before_any_work(tmp_path, capsys):
    afile = tmp_path / "a-file"
    afile.write_text("x")
    assert "--out" in _err(capsys, ["demo", "--out", str(afile), "--quiet"])
    assert "--json" in _err(capsys, ["train", "-o", str(tmp_path / "ok.json"), "--json", str(afile / "x.json"), "--quiet"])
    assert not (tmp_path / "ok.json").exists()   # nothing was learned, nothing written
    assert "is a folder" in _err(capsys, ["data", "plot", "-o", str(tmp_path), "--quiet"])
    assert not (tmp_path.parent / f"{tmp_path.name}.png").exists()
    assert "--plot" in _err(capsys, ["sample", "--plot", str(tmp_path), "--quiet"])


def test_options_without_values_are_named(capsys):
    assert "--kinds ','" in _err(capsys, ["compare", "--kinds", ",", "--quiet"])
    assert "--methods ','" in _err(capsys, ["compare", "--methods", ",", "--quiet"])
    assert "--seed -1" in _err(capsys, ["train", "--seed", "-1", "--quiet"])


def test_unaffordable_sample_count_is_refused_with_the_estimate(capsys):
    err = _err(capsys, ["sample", "--samples", "1000000000", "--quiet", "--limit", "2"])
    assert "--samples 1000000000" in err and "GB" in err


def test_learn_reward_needs_demonstrations():
    from irl import learn_reward
    with pytest.raises(ValueError, match="no demonstrations"):
        learn_reward([])


def test_empty_scenario_folder_and_unreadable_map(tmp_path, monkeypatch):
    import roundabout_env.lanelets as lanelets
    import roundabout_env.roadmap as roadmap
    from roundabout_env.scenario import load_scenario
    (tmp_path / "maps").mkdir()
    (tmp_path / "recorded_trackfiles" / "EMPTY").mkdir(parents=True)
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    (tmp_path / "maps" / "EMPTY.osm").write_bytes((default_root() / "maps" / f"{SYNTHETIC_SCENARIO}.osm").read_bytes())
    with pytest.raises(DataError, match="no vehicle_tracks_NNN.csv"):
        load_scenario(tmp_path, "EMPTY", progress=False)

    def no_permission(path, *a, **k):
        raise PermissionError(13, "Permission denied", str(path))
    monkeypatch.setattr(lanelets, "open", no_permission, raising=False)   # the module that reads map files
    with pytest.raises(DataError, match=r"EMPTY\.osm: cannot read the map file \(Permission denied\)"):
        roadmap.RoadMap.load(tmp_path / "maps" / "EMPTY.osm")


# --- the embedded synthetic data is re-checked ---------------------------------------------------

def test_cut_or_missing_synthetic_files_are_regenerated(tmp_path, monkeypatch):
    from roundabout_env.cache import CacheWarning
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    good = default_root()
    monkeypatch.setenv("SMIRL_CACHE", str(tmp_path))
    import shutil
    shutil.copytree(good, tmp_path / good.name)   # a copy to damage (generation takes a while)
    root = tmp_path / good.name
    csv = root / "recorded_trackfiles" / SYNTHETIC_SCENARIO / "vehicle_tracks_000.csv"
    original = csv.read_bytes()
    csv.write_bytes(original[: len(original) // 2])
    with pytest.warns(CacheWarning, match="vehicle_tracks_000.csv differs"):
        assert default_root() == root
    assert csv.read_bytes() == original
    (root / "maps" / f"{SYNTHETIC_SCENARIO}.osm").unlink()
    with pytest.warns(CacheWarning, match="is missing"):
        default_root()
    assert (root / "maps" / f"{SYNTHETIC_SCENARIO}.osm").is_file()


# --- the environment: configs and actions --------------------------------------------------------

def _obs_finite(obs) -> bool:
    parts = obs.values() if isinstance(obs, dict) else [obs]
    return all(np.isfinite(np.asarray(p, float)).all() for p in parts)


@pytest.mark.parametrize("over,match", [
    ({"reward": {"progress": float("nan")}}, "progress: expected a finite number"),
    ({"goal_tolerance": float("inf")}, "goal_tolerance: expected a finite number"),
    ({"observation": {"features": []}}, "observation.features is empty"),
    ({"agents": {"idm_min_gap": -3}}, "idm_min_gap must be >= 0"),
    ({"observation": {"features_range": {"speed": [0, 1]}}}, "unknown keys \\['speed'\\]"),
    ({"reward": {"features": ["bogus"]}}, "reward.features: unknown \\['bogus'\\]"),
    ({"action": {"acceleration_range": ["a", "b"]}}, "acceleration_range must be two finite numbers"),
    ({"reward": {"features": ["fut_dist"]}}, "need the interacting vehicle of ID episodes"),
])
def test_bad_env_configs_are_refused_at_construction(over, match):
    from roundabout_env.env import ConfigError
    from test_env import toy_env
    with pytest.raises(ConfigError, match=match):
        toy_env(config=over)


config_values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10 ** 6),
                          st.booleans(), st.text(max_size=3), st.none(),
                          st.lists(st.one_of(st.floats(), st.text(max_size=2)), max_size=3),
                          st.dictionaries(st.sampled_from(["x", "vx", "speed"]), st.lists(st.floats(), max_size=3),
                                          max_size=2))
config_keys = st.sampled_from([("reward", "progress"), ("goal_tolerance",), ("agents", "idm_min_gap"),
                               ("observation", "features"), ("observation", "features_range"), ("reward", "features"),
                               ("action", "acceleration_range"), ("horizon",), ("offroad_margin",),
                               ("agents", "handover_distance"), ("observation", "vehicles_count"),
                               ("action", "n_proposals")])


@PROPERTY
@given(key=config_keys, value=config_values)
def test_random_env_configs_are_refused_or_sane(key, value):
    from roundabout_env.env import ConfigError
    from roundabout_env.env.config import EnvConfig, merge_config
    over: dict = {key[-1]: value}
    for k in reversed(key[:-1]):
        over = {k: over}
    try:
        cfg = merge_config(EnvConfig(), over)
    except ConfigError as e:
        assert key[-1] in str(e)
        return

    def numbers(x):
        if isinstance(x, dict):
            return [v for y in x.values() for v in numbers(y)]
        if isinstance(x, (list, tuple)):
            return [v for y in x for v in numbers(y)]
        return [x] if isinstance(x, (int, float)) and not isinstance(x, bool) else []
    assert all(math.isfinite(v) for v in numbers(cfg.to_dict()))


@pytest.fixture(scope="module")
def continuous_env():
    from test_env import toy_env
    return toy_env()


@pytest.fixture(scope="module")
def proposal_env():
    from test_env import toy_env

    def proposer(req):
        s0 = float(req.demonstration.reference.project(req.xy)[0])
        s = s0 + np.linspace(2.0, 8.0, req.k)[:, None] * 0.1 * np.arange(1, req.horizon + 1)
        return req.demonstration.reference.point(s)[0]
    return toy_env(config={"action": {"type": "proposal", "n_proposals": 4, "decision_period": 2}}, proposer=proposer)


actions = st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=4),
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 20), st.text(max_size=2), st.none(),
    st.lists(st.lists(st.floats(-2, 2), min_size=2, max_size=2), min_size=1, max_size=2))


@pytest.mark.parametrize("mode", ["continuous", "proposal"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(action=actions)
def test_random_actions_are_refused_or_give_finite_steps(request, mode, action):
    env = request.getfixturevalue(f"{mode}_env")
    env.reset(seed=0)
    try:
        obs, reward, terminated, truncated, info = env.step(action)
    except ValueError as e:
        assert "action" in str(e)
        return
    assert _obs_finite(obs) and env.observation_space.contains(obs) and math.isfinite(reward)
    assert np.isfinite(env.vehicle.position).all()


@pytest.mark.parametrize("action,match", [([float("nan"), 0.0], "NaN"), (np.zeros(3), "shape \\(3,\\)"),
                                          (["a", "b"], "expected two numbers")])
def test_bad_continuous_actions(continuous_env, action, match):
    continuous_env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        continuous_env.step(action)


@pytest.mark.parametrize("action", [3.7, [1, 2], "1", True])
def test_bad_proposal_actions(proposal_env, action):
    proposal_env.reset(seed=0)
    with pytest.raises(ValueError, match="proposal action"):
        proposal_env.step(action)


def test_reset_episode_option_must_be_an_index(continuous_env):
    from roundabout_env.env import ConfigError
    with pytest.raises(ConfigError, match="episode='abc'"):
        continuous_env.reset(options={"episode": "abc"})
    with pytest.raises(ConfigError, match="outside"):
        continuous_env.reset(options={"episode": 99})
    continuous_env.reset(options={"episode": 1})
    assert continuous_env.episode == 1


def test_an_id_reward_wraps_an_id_episode_env():
    import gymnasium
    import roundabout_env  # noqa: F401  (registers SMIRLRoundabout-v0)
    from roundabout_env.features import ID_FEATURES
    from irl.rl.wrappers import LearnedRewardWrapper
    reward = LinearReward(ID_FEATURES, (1.0,) * 6, (1.0,) * 6)
    with pytest.raises(ValueError, match="need ID episodes"):
        LearnedRewardWrapper(gymnasium.make("SMIRLRoundabout-v0"), reward)
    with pytest.raises(ValueError, match="make it with config"):
        LearnedRewardWrapper(gymnasium.make("SMIRLRoundabout-v0", config={"episodes": "ID"}), reward)
    env = LearnedRewardWrapper(gymnasium.make("SMIRLRoundabout-v0", config={
        "episodes": "ID", "reward": {"features": list(ID_FEATURES)}}), reward)
    env.reset(seed=0)
    for _ in range(int(env.unwrapped.demonstration.n) + 5):   # past the log's end too
        obs, r, terminated, truncated, info = env.step(np.zeros(2))
        assert math.isfinite(r) and info["learned_reward"] <= 0 and _obs_finite(obs)   # r adds the safety terms
        if terminated or truncated:
            break
