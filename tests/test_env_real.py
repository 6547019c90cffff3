"""SMIRLRoundabout-v0 on the real INTERACTION recordings (FT, ID, train split); skipped without the data."""
from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import gymnasium
import numpy as np
import pytest

from roundabout_env.registration import ENV_ID, register_envs


@pytest.fixture(scope="module")
def ft_env(real_root):
    register_envs()
    env = gymnasium.make(ENV_ID, config={"data_root": str(real_root), "scenario": "DR_USA_Roundabout_FT",
                                         "episodes": "ID", "split": "train"})
    yield env
    env.close()


def test_replayed_agents_are_at_their_logged_positions(ft_env):
    u = ft_env.unwrapped
    ft_env.reset(seed=0)
    ag = u.demonstration.agents
    assert len(ag) > 0
    for _ in range(30):
        _, _, term, trunc, _ = ft_env.step(u.log_action())
        f = u.frame
        present = {v.track_id: v for v in u.road.vehicles[1:]}
        assert set(present) == {int(t) for t, ok in zip(ag.ids, ag.valid[:, f]) if ok}
        for i, tid in enumerate(ag.ids):
            if ag.valid[i, f]:
                np.testing.assert_array_equal(present[int(tid)].position, ag.xy[i, f])
        if term or trunc:
            break


@pytest.mark.parametrize("episode", [0, 3])
def test_ego_following_its_demonstration_reproduces_the_log(ft_env, episode):
    u = ft_env.unwrapped
    ft_env.reset(seed=0, options={"episode": episode})
    done = False
    while not done:
        _, _, term, trunc, info = ft_env.step(u.log_action())
        done = term or trunc
    m = info["metrics"]
    assert m["ade"] < 0.1, m
    assert not m["offroad"]
    assert m["steps"] == u.demonstration.n - 1 or m["reached_goal"]


def test_check_env_on_real_data(real_root):
    from gymnasium.utils.env_checker import check_env
    from irl.rl.environment import make_env   # the registered factory: the demonstrations of the configured data
    env = make_env(config={"data_root": str(real_root), "scenario": "DR_USA_Roundabout_FT",
                                     "episodes": "ID", "split": "train"})
    check_env(env, skip_render_check=True)
