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
