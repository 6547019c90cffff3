"""Demonstrations: non-interactive drives (NID) and interactive merging pairs (ID).

Types first; the selection rules (routing-graph based) follow below them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from roundabout_env.kinematics import DT, Kinematics, kinematics
from roundabout_env.reference import ReferencePath


@dataclass(frozen=True, eq=False)
class Agents:
    """The recorded agents around a demonstration, on its N frames (NaN / invalid where absent)."""

    ids: np.ndarray        # (A,) track ids
    xy: np.ndarray         # (A, N, 2)
    heading: np.ndarray    # (A, N)
    speed: np.ndarray      # (A, N)
    length: np.ndarray     # (A,)
    width: np.ndarray      # (A,)
    valid: np.ndarray      # (A, N) bool

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True, eq=False)
class Interaction:
    """The other vehicle of an ID pair and the conflict (merge) point they share."""

    other_id: int
    other_xy: np.ndarray           # (N, 2) recorded positions of the other vehicle
    other_length: float
    other_width: float
    conflict_xy: np.ndarray        # (2,) the merge point
    ego_s0: float                  # ego's arc length to the conflict point at the first frame, along its own path
    other_s: np.ndarray            # (N,) other's arc length to the conflict point (negative once past it)
    ego_first: bool                # the ego reached the conflict point before the other (it "passed")

    @cached_property
    def other_kin(self) -> Kinematics:
        return kinematics(self.other_xy)


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One demonstration: the ego's recorded trajectory and everything a sampler or env needs around it."""

    key: str                      # "<scenario>/<file NNN>/<track id>[-<other id>]"
    kind: str                     # "NID" or "ID"
    scenario: str
    file_index: int
    track_id: int
    frames: np.ndarray            # (N,) frame ids on the 10 Hz grid
    xy: np.ndarray                # (N, 2) recorded ego positions
    length: float
    width: float
    route: tuple[str, str]        # (entry arm, exit arm) labels, e.g. ("W", "E")
    lanelets: tuple[int, ...]     # the route's lanelet sequence
    reference: ReferencePath      # the route's centreline
    v_des: float                  # the map's speed limit, m/s
    agents: Agents                # surrounding recorded agents during the horizon
    interaction: Interaction | None = None
    split: str = ""               # "train", "test" or "reserve"
    meta: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.frames)

    @property
    def duration(self) -> float:
        return (self.n - 1) * DT

    @cached_property
    def kin(self) -> Kinematics:
        """Smoothed ego kinematics (Savitzky-Golay; the only kinematics to use)."""
        return kinematics(self.xy)

    @property
    def initial_state(self) -> dict:
        """Position, heading, speed and longitudinal acceleration at the first frame (smoothed)."""
        k = self.kin
        return {"xy": k.xy[0].copy(), "heading": float(k.heading[0]), "speed": float(k.speed[0]),
                "a_lon": float(k.a_lon[0])}
