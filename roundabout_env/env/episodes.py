"""Where the episodes of SMIRLRoundabout-v0 come from and in which order they are played.

Episodes are injected (``demonstrations=`` and ``road_map=``), or loaded for the configured data by an
injected ``episode_loader(config) -> (road maps, episodes)``, where the road maps are one map for every
episode or a sequence with each episode's map (episodes of several scenarios). The environment does not
know how demonstrations are selected (that is ``irl.data``); the registered ``gymnasium.make`` factory
(:mod:`irl.rl.environment`) passes the loader of demonstrations.

The order is a seeded permutation (:class:`EpisodeOrder`), so that vector-env workers with different
seeds (or ranks) play different episode sequences; ``reset(options={"episode": ...})`` selects one by
index or by key (:func:`episode_index`).
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from roundabout_env.env.config import ConfigError, EnvConfig
from roundabout_env.episode import Episode

DATA_KEYS = ("data_root", "scenario", "episodes", "drive_of", "split")   # the config fields that select the episodes
EpisodeLoader = Callable[[EnvConfig], "tuple[object, Sequence[Episode]]"]


def episodes_for(config: EnvConfig, demonstrations: Sequence[Episode] | None, road_map,
                 loader: EpisodeLoader | None) -> tuple[list, list[Episode]]:
    """(each episode's road map, episodes) of an env: the injected ones, else the loader's for ``config``."""
    if demonstrations is not None:
        if road_map is None:
            raise ConfigError("demonstrations= given without road_map=")
        episodes = list(demonstrations)
    elif loader is not None:
        road_map, episodes = loader(config)
        episodes = list(episodes)
    else:
        raise ConfigError("SMIRLRoundaboutEnv needs episodes: pass demonstrations= and road_map=, or "
                          "episode_loader=; gymnasium.make('SMIRLRoundabout-v0') wires the demonstrations loader")
    if not episodes:
        raise ConfigError(f"no {config.episodes} episodes in split {config.split!r}"
                          + (f" of {config.scenario} under {config.data_root}" if config.data_root else ""))
    maps = list(road_map) if isinstance(road_map, (list, tuple)) else [road_map] * len(episodes)
    if len(maps) != len(episodes):
        raise ConfigError(f"{len(maps)} road maps for {len(episodes)} episodes: give one map, or one per episode")
    return maps, episodes


class EpisodeOrder:
    """The sequence of episode indices an env plays in ``order="sequential"``: every episode once per pass,
    each pass a permutation drawn from ``(seed, rank)``; a seeded reset restarts it. Never seeded: 0, 1, ...
    in the episodes' order."""

    def __init__(self, n: int, rank: int = 0):
        self.n, self.rank = n, rank
        self._rng: np.random.Generator | None = None
        self._pass = np.arange(n)
        self._at = -1

    def restart(self, seed: int) -> None:
        self._rng = np.random.default_rng([seed, self.rank])
        self._pass = self._rng.permutation(self.n)
        self._at = -1

    def next(self) -> int:
        self._at += 1
        if self._at == self.n:
            self._at = 0
            if self._rng is not None:
                self._pass = self._rng.permutation(self.n)
        return int(self._pass[self._at])


def episode_index(episodes: Sequence[Episode], choice) -> int:
    """The index of ``reset(options={"episode": choice})``: an index, or an episode's key
    ("<scenario>/<file NNN>/<track id>[-<other id>]")."""
    n = len(episodes)
    if isinstance(choice, str):
        keys = [e.key for e in episodes]
        if choice not in keys:
            raise ConfigError(f"reset option episode={choice!r}: no episode has this key; {n} episodes, e.g. "
                              + ", ".join(repr(k) for k in keys[:3]))
        return keys.index(choice)
    if isinstance(choice, bool) or not isinstance(choice, (int, np.integer)):
        raise ConfigError(f"reset option episode={choice!r}: expected an episode index (an integer) or key (a string)")
    if not 0 <= int(choice) < n:
        raise ConfigError(f"reset option episode={int(choice)} outside 0..{n - 1}")
    return int(choice)
