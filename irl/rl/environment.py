"""The registered factory of ``SMIRLRoundabout-v0``: the environment with its defaults wired in.

``roundabout_env`` is the world and never imports ``irl``; but the defaults of its environment are
learning-side objects: the episodes are demonstrations selected by :mod:`irl.data.demonstrations`, and
the proposal action's trajectories come from the SMIRL sampler (:class:`irl.rl.proposals.SamplerProposer`).
So the factory lives here, at the top, and ``roundabout_env/registration.py`` registers it by its string
entry point ``"irl.rl.environment:make_env"``: Gymnasium imports it only when ``gymnasium.make`` is
called, so importing ``roundabout_env`` stays free of ``irl`` while ``gymnasium.make("SMIRLRoundabout-v0")``
keeps working with no arguments. Constructing :class:`~roundabout_env.env.roundabout.SMIRLRoundaboutEnv`
directly takes injected episodes, loader and proposer instead.
"""
from __future__ import annotations

import multiprocessing

from irl.data.demonstrations import load_demonstrations
from irl.rl.proposals import SamplerProposer
from roundabout_env.dataset import InteractionDataset
from roundabout_env.env.config import EnvConfig
from roundabout_env.env.roundabout import SMIRLRoundaboutEnv
from roundabout_env.scenario import load_scenario


def load_demonstration_episodes(config: EnvConfig):
    """(road map, demonstrations) of the configured data: ``data_root``/``scenario`` (None: the embedded
    synthetic roundabout, generated and cached on demand), ``episodes`` kind and ``split``."""
    if config.data_root is None:
        from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
        root, scenario = default_root(), SYNTHETIC_SCENARIO
    else:
        root, scenario = config.data_root, config.scenario
    ds = InteractionDataset(root)
    road_map = ds.load_map(scenario)
    # inside a daemonic worker (SB3's SubprocVecEnv) the track files cannot load in a process pool
    workers = 1 if multiprocessing.current_process().daemon else None
    sc = load_scenario(ds, scenario, progress=False, workers=workers)
    return road_map, load_demonstrations(sc, scenario, kind=config.episodes, progress=False).split(config.split)


def make_env(config: dict | None = None, render_mode: str | None = None, **kwargs) -> SMIRLRoundaboutEnv:
    """SMIRLRoundaboutEnv with the demonstrations loader and the SMIRL sampler as defaults (both can still
    be injected: ``demonstrations=``/``road_map=``, ``episode_loader=``, ``proposer=``)."""
    kwargs.setdefault("episode_loader", load_demonstration_episodes)
    if kwargs.get("proposer") is None:
        kwargs["proposer"] = SamplerProposer()
    return SMIRLRoundaboutEnv(config=config, render_mode=render_mode, **kwargs)
