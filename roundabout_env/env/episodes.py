"""Where the episodes of SMIRLRoundabout-v0 come from: injected (``demonstrations=`` and ``road_map=``), or
loaded for the configured data by an injected ``episode_loader(config) -> (road_map, episodes)``.

The environment does not know how demonstrations are selected (that is ``irl.data``); the registered
``gymnasium.make`` factory (:mod:`irl.rl.environment`) passes the loader of demonstrations.
"""
from __future__ import annotations

from typing import Callable, Sequence

from roundabout_env.env.config import ConfigError, EnvConfig
from roundabout_env.episode import Episode

DATA_KEYS = ("data_root", "scenario", "episodes", "split")   # the config fields that select the episodes
EpisodeLoader = Callable[[EnvConfig], "tuple[object, Sequence[Episode]]"]


def episodes_for(config: EnvConfig, demonstrations: Sequence[Episode] | None, road_map,
                 loader: EpisodeLoader | None) -> tuple[object, list[Episode]]:
    """(road map, episodes) of an env: the injected ones, else the loader's for ``config``."""
    if demonstrations is not None:
        if road_map is None:
            raise ConfigError("demonstrations= given without road_map=")
        road_map, episodes = road_map, list(demonstrations)
    elif loader is not None:
        road_map, episodes = loader(config)
        episodes = list(episodes)
    else:
        raise ConfigError("SMIRLRoundaboutEnv needs episodes: pass demonstrations= and road_map=, or "
                          "episode_loader=; gymnasium.make('SMIRLRoundabout-v0') wires the demonstrations loader")
    if not episodes:
        raise ConfigError(f"no {config.episodes} demonstrations in split {config.split!r}"
                          + (f" of {config.scenario} under {config.data_root}" if config.data_root else ""))
    return road_map, episodes
