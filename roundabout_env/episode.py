"""What an episode of the world is, for everyone who reads one: the environment, the features, the sampler
and the learners. ``irl``'s Demonstration is one (it satisfies :class:`Episode`); the environment's
planning problems are others. The types live here, below both packages, so neither imports the other.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from roundabout_env.reference import ReferencePath


@dataclass(frozen=True, eq=False)
class Agents:
    """Recorded agents on an episode's N frames (NaN / invalid where absent): the one agent-arrays type."""

    ids: np.ndarray        # (A,) track ids
    xy: np.ndarray         # (A, N, 2)
    heading: np.ndarray    # (A, N)
    speed: np.ndarray      # (A, N)
    length: np.ndarray     # (A,)
    width: np.ndarray      # (A,)
    valid: np.ndarray      # (A, N) bool

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, keep: np.ndarray) -> "Agents":
        """The agents selected by ``keep`` (a bool mask or indices over A)."""
        return Agents(self.ids[keep], self.xy[keep], self.heading[keep], self.speed[keep], self.length[keep],
                      self.width[keep], self.valid[keep])

    @staticmethod
    def empty(n: int) -> "Agents":
        return Agents(np.zeros(0, int), np.zeros((0, n, 2)), np.zeros((0, n)), np.zeros((0, n)), np.zeros(0),
                      np.zeros(0), np.zeros((0, n), bool))


class EpisodeInteraction(Protocol):
    """The other vehicle of an interactive (ID) episode and the conflict point they share."""

    other_id: int
    other_xy: np.ndarray       # (N, 2)
    other_s: np.ndarray        # (N,) its arc length left to the conflict point
    ego_s0: float              # the ego's arc length to the conflict point at frame 0
    conflict_xy: np.ndarray    # (2,)


class Episode(Protocol):
    """The attributes the environment, the features and the sampler read from an episode."""

    key: str
    xy: np.ndarray                           # (N, 2) the ego's recorded positions
    length: float
    width: float
    reference: "ReferencePath"               # the route's centreline
    v_des: float                             # m/s, the map's speed limit
    agents: Agents
    interaction: EpisodeInteraction | None

    @property
    def n(self) -> int: ...

    @property
    def initial_state(self) -> dict: ...     # xy, heading, speed, a_lon at frame 0
