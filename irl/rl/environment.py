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

from irl.data.demonstrations import load_demonstrations, whole_drives
from irl.data.episode_cache import cached_episodes
from irl.rl.proposals import SamplerProposer
from roundabout_env.dataset import InteractionDataset
from roundabout_env.env.config import ConfigError, EnvConfig
from roundabout_env.env.roundabout import SMIRLRoundaboutEnv
from roundabout_env.scenario import load_scenario

ROUNDABOUT_MARK = "Roundabout"   # INTERACTION names its roundabout scenarios DR_<country>_Roundabout_<site>


def scenarios_of(config: EnvConfig, ds: InteractionDataset) -> list[str]:
    """The scenarios ``config.scenario`` names: one, a list, or "all" (every roundabout scenario of the root,
    hidden folders left out); an unknown name is an error naming the available ones."""
    available = [s for s in ds.scenarios if ROUNDABOUT_MARK in s and not s.startswith(".")]
    if config.scenario == "all":
        if not available:
            raise ConfigError(f"scenario 'all': no roundabout scenarios (names with {ROUNDABOUT_MARK!r}) "
                              f"under {ds.root}")
        return available
    names = [config.scenario] if isinstance(config.scenario, str) else list(config.scenario)
    unknown = [s for s in names if s not in ds.scenarios]
    if unknown:
        raise ConfigError(f"scenario: unknown {unknown} under {ds.root}; available: {', '.join(available)}, or 'all'")
    return names


def load_demonstration_episodes(config: EnvConfig):
    """(each episode's road map, demonstrations) of the configured data: ``data_root``/``scenario`` (None:
    the embedded synthetic roundabout, generated and cached on demand), ``episodes`` kind (``"drive"``: the
    whole drives of the egos of the ``drive_of`` demonstrations) and ``split``; read from the episode cache
    (:mod:`irl.data.episode_cache`) unless ``cache_episodes`` is off."""
    if config.data_root is None:
        from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
        ds, scenarios = InteractionDataset(default_root()), [SYNTHETIC_SCENARIO]
    else:
        ds = InteractionDataset(config.data_root)
        scenarios = scenarios_of(config, ds)
    # inside a daemonic worker (SB3's SubprocVecEnv) the track files cannot load in a process pool
    workers = 1 if multiprocessing.current_process().daemon else None
    kind = config.drive_of if config.episodes == "drive" else config.episodes
    selection = {"episodes": config.episodes, "kind": kind, "split": config.split}
    maps, episodes = [], []
    for scenario in scenarios:
        def extract(scenario=scenario):
            sc = load_scenario(ds, scenario, progress=False, workers=workers)
            demos = load_demonstrations(sc, scenario, kind=kind, progress=False).split(config.split)
            return whole_drives(sc, demos) if config.episodes == "drive" else demos
        demos = cached_episodes(ds, scenario, selection, extract) if config.cache_episodes else extract()
        maps += [ds.load_map(scenario)] * len(demos)
        episodes += demos
    return maps, episodes


def make_env(config: dict | None = None, render_mode: str | None = None, **kwargs) -> SMIRLRoundaboutEnv:
    """SMIRLRoundaboutEnv with the demonstrations loader and the SMIRL sampler as defaults (both can still
    be injected: ``demonstrations=``/``road_map=``, ``episode_loader=``, ``proposer=``)."""
    kwargs.setdefault("episode_loader", load_demonstration_episodes)
    if kwargs.get("proposer") is None:
        kwargs["proposer"] = SamplerProposer()
    return SMIRLRoundaboutEnv(config=config, render_mode=render_mode, **kwargs)
