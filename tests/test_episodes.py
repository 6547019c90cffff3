"""Episodes of SMIRLRoundabout-v0: the goal the human's drive reaches, the seeded order, selection by key,
several scenarios, whole-drive episodes and the episode cache."""
from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import numpy as np
import pytest

from irl.rl.environment import make_env
from roundabout_env.episode import goal_station


def replay_human(env, index: int) -> dict:
    """Run episode ``index`` with the ego replaying its own log; the episode's metrics."""
    env.reset(seed=0, options={"episode": index})
    while True:
        _, _, term, trunc, info = env.step(env.log_action())
        if term or trunc:
            return info["metrics"]


def assert_human_reaches_every_goal(env, followed_within: float | None = None):
    """Every episode's goal is reached by the log-replayed human; with ``followed_within`` [m], every
    episode whose log the ego follows within that ADE (a log the kinematic ego cannot follow, such as a
    car rolling backwards at its first frames, is a tracking failure, not a goal beyond reach)."""
    missed = []
    for i, demo in enumerate(env.demonstrations):
        m = replay_human(env, i)
        if followed_within is not None and m["ade"] > followed_within:
            continue
        if not m["reached_goal"]:
            missed.append((demo.key, round(env.goal_s - env.s_now, 2)))
    assert not missed, f"the log-replayed human misses the goal (key, metres short): {missed}"


def test_goal_is_where_the_human_drive_ends_synthetic():
    env = make_env()   # the embedded synthetic roundabout
    for demo in env.demonstrations:
        s_end = float(demo.reference.project(demo.xy[-1])[0])
        assert goal_station(demo) == pytest.approx(s_end)
        assert goal_station(demo) <= demo.reference.length
    assert_human_reaches_every_goal(env)


def test_the_goal_is_not_reached_at_the_start():
    env = make_env()
    env.reset(seed=0, options={"episode": 0})
    assert env.goal_s - env.s_now > env.cfg.goal_tolerance
    assert not env.reached_goal


def test_log_replayed_human_reaches_the_goal_on_sr_nid_test_episodes(real_root):
    env = make_env(config={"data_root": str(real_root), "scenario": "DR_USA_Roundabout_SR", "episodes": "NID",
                           "split": "test"})
    assert len(env.demonstrations) == 33
    assert_human_reaches_every_goal(env)


def test_log_replayed_human_reaches_the_goal_on_ft_id_test_episodes(real_root):
    # one of FT's 83 ID test egos (014/150) creeps backwards at its first frames: the ego starts facing the
    # wrong way and cannot follow its log (ADE 3 m); every episode the ego follows reaches its goal
    env = make_env(config={"data_root": str(real_root), "scenario": "DR_USA_Roundabout_FT", "episodes": "ID",
                           "split": "test"})
    assert_human_reaches_every_goal(env, followed_within=0.5)


# ---------------------------------------------------------------------------------------------- order
def sequence(env, seed: int, n: int) -> list[str]:
    keys = [env.reset(seed=seed)[1]["demonstration"]]
    return keys + [env.reset()[1]["demonstration"] for _ in range(n - 1)]


def test_sequential_order_is_a_seeded_permutation_per_pass():
    env = make_env()
    n = len(env.demonstrations)
    first = sequence(env, 0, 2 * n)
    assert sorted(first[:n]) == sorted(d.key for d in env.demonstrations)       # each once per pass
    assert sorted(first[n:]) == sorted(first[:n]) and first[n:] != first[:n]    # the next pass: another order
    assert sequence(env, 0, 2 * n) == first                                     # same seed, same episodes
    assert sequence(env, 1, n) != first[:n]
    ranked = make_env(config={"rank": 1})
    assert sequence(ranked, 0, n) != first[:n]                                  # same seed, another rank
    unseeded = make_env()
    assert [unseeded.reset()[1]["episode_index"] for _ in range(3)] == [0, 1, 2]


def test_vector_envs_with_seeds_0_to_3_play_four_different_sequences():
    import gymnasium
    from roundabout_env.registration import ENV_ID, register_envs
    register_envs()
    venv = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make(ENV_ID) for _ in range(4)])
    _, info = venv.reset(seed=[0, 1, 2, 3])
    firsts = [list(info["episode_index"])]
    for _ in range(5):   # a reset per worker, as an autoreset does at the end of an episode
        firsts.append([e.unwrapped.reset()[1]["episode_index"] for e in venv.envs])
    per_worker = [tuple(col) for col in zip(*firsts)]
    assert len(set(per_worker)) == 4, per_worker
    venv.close()


def test_sb3_make_vec_env_workers_play_different_sequences():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env
    from roundabout_env.registration import ENV_ID, register_envs
    register_envs()
    venv = make_vec_env(ENV_ID, n_envs=4, seed=0)   # SB3 seeds worker i with 0 + i
    venv.reset()
    firsts = [[e.unwrapped.episode for e in venv.envs]]
    for _ in range(5):
        firsts.append([e.unwrapped.reset()[1]["episode_index"] for e in venv.envs])
    assert len({tuple(col) for col in zip(*firsts)}) == 4
    venv.close()


# ---------------------------------------------------------------------------------------------- selection
def test_reset_selects_an_episode_by_its_key():
    from roundabout_env.env import ConfigError
    env = make_env()
    key = env.demonstrations[7].key
    _, info = env.reset(seed=0, options={"episode": key})
    assert info["demonstration"] == key and info["episode_index"] == 7
    with pytest.raises(ConfigError, match=r"episode='SMIRL_Synthetic_Roundabout/999/1': no episode has this key;"
                                          r" 25 episodes, e\.g\. 'SMIRL_Synthetic_Roundabout/000/"):
        env.reset(options={"episode": "SMIRL_Synthetic_Roundabout/999/1"})
    with pytest.raises(ConfigError, match="outside 0..24"):
        env.reset(options={"episode": 25})


def test_episodes_of_several_scenarios_drive_on_their_own_maps():
    import copy
    base = make_env()
    other_map = copy.copy(base.road_map)   # another map object: each episode must drive on its own
    demos = base.demonstrations[:2]
    env = make_env(episode_loader=lambda config: ([base.road_map, other_map], demos))
    env.reset(seed=0, options={"episode": 1})
    assert env.road_map is other_map and env.network.road_map is other_map
    env.step(env.log_action())
    env.reset(seed=0, options={"episode": 0})
    assert env.road_map is base.road_map and env.network.road_map is base.road_map


def test_scenario_list_and_all_on_the_real_root(real_root):
    from roundabout_env.env import ConfigError
    from irl.rl.environment import scenarios_of
    from roundabout_env.dataset import InteractionDataset
    from roundabout_env.env.config import EnvConfig
    ds = InteractionDataset(real_root)
    names = scenarios_of(EnvConfig(data_root=str(real_root), scenario="all"), ds)
    assert "DR_USA_Roundabout_SR" in names and all("Roundabout" in s and not s.startswith(".") for s in names)
    assert scenarios_of(EnvConfig(data_root=str(real_root), scenario=("DR_USA_Roundabout_SR",)), ds) == \
        ["DR_USA_Roundabout_SR"]
    with pytest.raises(ConfigError, match=r"scenario: unknown \['DR_XXX'\].*available: DR_USA_Roundabout_EP"):
        scenarios_of(EnvConfig(data_root=str(real_root), scenario=["DR_XXX"]), ds)
    env = make_env(config={"data_root": str(real_root), "scenario": ["DR_USA_Roundabout_SR", "DR_USA_Roundabout_EP"],
                           "episodes": "ID", "split": "test"})   # EP has no NID drives
    scen = {d.scenario for d in env.demonstrations}
    assert scen == {"DR_USA_Roundabout_SR", "DR_USA_Roundabout_EP"}
    ep = next(i for i, d in enumerate(env.demonstrations) if d.scenario == "DR_USA_Roundabout_EP")
    env.reset(seed=0, options={"episode": ep})
    assert env.road_map is not env._episode_maps[0]
    env.step(env.log_action())


# ---------------------------------------------------------------------------------------------- drives
@pytest.mark.parametrize("drive_of", ["ID", "NID"])
def test_drive_episodes_span_the_egos_whole_drive_and_the_human_reaches_their_goal(drive_of):
    windows = make_env(config={"episodes": drive_of, "split": "all"}).demonstrations
    env = make_env(config={"episodes": "drive", "drive_of": drive_of, "split": "all"})
    drives = {d.key: d for d in env.demonstrations}
    egos = {f"{w.scenario}/{w.file_index:03d}/{w.track_id}" for w in windows}
    assert set(drives) == egos                                    # one drive per ego
    for w in windows:
        d = drives[f"{w.scenario}/{w.file_index:03d}/{w.track_id}"]
        assert d.kind == "drive" and d.interaction is None
        assert d.frames[0] <= w.frames[0] and d.frames[-1] >= w.frames[-1]
        np.testing.assert_array_equal(d.xy[w.frames - d.frames[0]], w.xy)
    if drive_of == "ID":
        assert np.median([d.n for d in drives.values()]) > 2 * np.median([w.n for w in windows])
    assert_human_reaches_every_goal(env)


# ---------------------------------------------------------------------------------------------- cache
def same_demonstration(a, b) -> None:
    for name in ("key", "kind", "scenario", "file_index", "track_id", "length", "width", "route", "lanelets",
                 "v_des", "split", "fold", "meta"):
        assert getattr(a, name) == getattr(b, name), name
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.xy, b.xy)
    for name in ("xy", "left_width", "right_width", "s", "heading", "curvature"):
        np.testing.assert_array_equal(getattr(a.reference, name), getattr(b.reference, name))
    assert a.reference.lanelet_ids == b.reference.lanelet_ids
    for name in ("ids", "xy", "heading", "speed", "length", "width", "valid"):
        x, y = getattr(a.agents, name), getattr(b.agents, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y)
    assert (a.interaction is None) == (b.interaction is None)
    if a.interaction is not None:
        for name in ("other_id", "other_length", "other_width", "ego_s0", "ego_first"):
            assert getattr(a.interaction, name) == getattr(b.interaction, name), name
        for name in ("other_xy", "conflict_xy", "other_s"):
            np.testing.assert_array_equal(getattr(a.interaction, name), getattr(b.interaction, name))


@pytest.mark.parametrize("episodes", ["NID", "ID", "drive"])
def test_cached_episodes_equal_the_extracted_ones(episodes, tmp_path, monkeypatch):
    monkeypatch.setenv("SMIRL_CACHE", str(tmp_path))
    fresh = make_env(config={"episodes": episodes, "split": "all", "cache_episodes": False}).demonstrations
    first = make_env(config={"episodes": episodes, "split": "all"}).demonstrations   # computes and stores
    assert len(list((tmp_path / "episodes").glob("*.npz"))) == 1
    cached = make_env(config={"episodes": episodes, "split": "all"}).demonstrations  # reads the entry
    assert len(fresh) == len(first) == len(cached) > 0
    for a, b in zip(fresh, cached):
        same_demonstration(a, b)
    shared = {id(d.reference) for d in fresh}
    assert len({id(d.reference) for d in cached}) == len(shared)   # shared references stay shared


def test_the_episode_cache_is_read_not_recomputed_and_keyed_on_the_files(tmp_path, monkeypatch):
    import shutil
    from irl.data import episode_cache
    from roundabout_env.dataset import InteractionDataset
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    monkeypatch.setenv("SMIRL_CACHE", str(tmp_path / "cache"))
    root = tmp_path / "root"
    shutil.copytree(default_root(), root)
    ds = InteractionDataset(root)
    calls = []
    compute = lambda: calls.append(1) or make_env(config={"cache_episodes": False}).demonstrations[:3]  # noqa: E731
    sel = {"episodes": "NID", "split": "train"}
    a = episode_cache.cached_episodes(ds, SYNTHETIC_SCENARIO, sel, compute)
    b = episode_cache.cached_episodes(ds, SYNTHETIC_SCENARIO, sel, compute)
    assert len(calls) == 1 and [d.key for d in a] == [d.key for d in b]
    track_file = ds.track_files(SYNTHETIC_SCENARIO)[0].path
    st, text = track_file.stat(), track_file.read_bytes()
    at = text.rindex(b"0")
    track_file.write_bytes(text[:at] + b"1" + text[at + 1:])   # same size, same modification time, other content
    os.utime(track_file, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert track_file.stat().st_size == st.st_size
    episode_cache.cached_episodes(ds, SYNTHETIC_SCENARIO, sel, compute)   # a changed file: another key
    assert len(calls) == 2
    episode_cache.cached_episodes(ds, SYNTHETIC_SCENARIO, {"episodes": "NID", "split": "test"}, compute)
    assert len(calls) == 3


@pytest.mark.parametrize("scenario", ["DR_USA_Roundabout_SR", "DR_USA_Roundabout_FT"])
def test_log_replayed_human_reaches_the_goal_of_real_test_drives(real_root, scenario):
    # the env's defaults (off-road termination on, agents replayed): every recorded test drive is drivable by
    # the kinematic ego (drives start after a backing-up move) and on the road by the env's margins
    env = make_env(config={"data_root": str(real_root), "scenario": scenario, "episodes": "drive", "drive_of": "ID",
                           "split": "test"})
    windows = make_env(config={"data_root": str(real_root), "scenario": scenario, "episodes": "ID", "split": "test"})
    assert np.median([d.n for d in env.demonstrations]) > 3 * np.median([d.n for d in windows.demonstrations])
    assert_human_reaches_every_goal(env)
