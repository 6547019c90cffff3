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
    other_length: float
    other_width: float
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


def final_station(reference, xy: np.ndarray, s0: float) -> float:
    """The station (reference arc length) of the last of positions ``xy`` that start at station ``s0``: the
    final position projected on the stretch of reference the drive can have reached (a route that passes near
    itself, a loop, would otherwise give the wrong lap). The sampler's goal and the env's share it."""
    from roundabout_env.geometry import project_to_polyline
    xy = np.asarray(xy, float)
    travelled = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    near = (reference.s >= s0 + 0.5 * travelled - 5.0) & (reference.s <= s0 + 1.5 * travelled + 5.0)
    if near.sum() < 2:
        return float(reference.project(xy[-1:])[0][0])
    first = int(np.argmax(near))
    return float(reference.s[first] + project_to_polyline(xy[-1:], reference.xy[near])[1][0])


def goal_station(episode: Episode) -> float:
    """The episode's goal: the station (arc length along its route's reference) where the human's recorded
    drive ends. Not the route's end: the recorded area (and a demonstration's window) stops short of it, so
    a goal there is one the human never reaches (on SR's NID test episodes the drives end 18-19 m before)."""
    xy = np.asarray(episode.xy, float)
    return final_station(episode.reference, xy, float(episode.reference.project(xy[:1])[0][0]))


def obstacles(episode: Episode) -> Agents:
    """Everything the ego must not hit: the episode's recorded agents and, for an ID pair, the other vehicle
    when it is not among them (heading and speed from its smoothed kinematics). Frames where an agent is
    absent or its state is not finite are invalid, with position and heading 0 there."""
    from roundabout_env.kinematics import kinematics
    ag, n = episode.agents, episode.n
    ids, xy, hd, sp = np.asarray(ag.ids), np.asarray(ag.xy, float).reshape(-1, n, 2), \
        np.asarray(ag.heading, float).reshape(-1, n), np.asarray(ag.speed, float).reshape(-1, n)
    valid, length, width = np.asarray(ag.valid, bool).reshape(-1, n), np.asarray(ag.length, float), \
        np.asarray(ag.width, float)
    other = episode.interaction
    if other is not None and other.other_id not in set(ids.tolist()):
        oxy = np.asarray(other.other_xy, float)
        kin = kinematics(oxy)
        ids, xy = np.r_[ids, other.other_id], np.concatenate([xy, oxy[None]])
        hd, sp = np.concatenate([hd, kin.heading[None]]), np.concatenate([sp, kin.speed[None]])
        valid = np.concatenate([valid, np.isfinite(oxy).all(-1)[None]])
        length, width = np.r_[length, other.other_length], np.r_[width, other.other_width]
    valid = valid & np.isfinite(xy).all(-1) & np.isfinite(hd)
    return Agents(ids, np.where(valid[..., None], xy, 0.0), np.where(valid, hd, 0.0), np.where(valid, sp, 0.0),
                  length, width, valid)
