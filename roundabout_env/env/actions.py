"""Ego action types: highway-env's ContinuousAction, and Discrete(K) choices among proposed trajectories."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.action import ActionType, ContinuousAction


@dataclass(frozen=True)
class ProposalRequest:
    """What a proposer gets every decision period: the ego's state and the scene over the next ``horizon``
    frames (frame 0 = now). Logged agents carry their recorded future; IDM-driven ones a constant-velocity
    prediction from their current state."""

    frame: int                 # simulation frame of the episode (index into the demonstration's frames)
    xy: np.ndarray             # (2,) ego position
    heading: float
    speed: float
    a_lon: float               # m/s^2, the ego's current longitudinal acceleration
    k: int                     # number of proposals wanted
    horizon: int               # frames each proposal must cover
    demonstration: object      # the episode's Demonstration (route reference, v_des, size, key)
    agents_xy: np.ndarray      # (A, horizon + 1, 2) the other agents from now on (NaN where absent)
    agents_heading: np.ndarray  # (A, horizon + 1)
    agents_speed: np.ndarray   # (A, horizon + 1)
    agents_valid: np.ndarray   # (A, horizon + 1) bool
    agents_length: np.ndarray  # (A,)
    agents_width: np.ndarray   # (A,)
    agents_ids: np.ndarray     # (A,)
    rng: np.random.Generator


class Proposer(Protocol):
    def __call__(self, request: ProposalRequest) -> np.ndarray:
        """(K, horizon, 2) positions of the ego at the next ``horizon`` frames, one row per proposal; rows
        of NaN mark missing proposals (the env substitutes braking along the route)."""


PROPOSAL_FEATURES = ("valid", "progress", "a_lon", "j_lon", "a_lat", "v_des", "clearance")


class ProposalAction(ActionType):
    """Discrete(K): every ``decision_period`` policy steps the proposer offers K trajectories from the current
    state (they are in the observation before the choice) and the ego tracks the chosen one; between
    decisions the action is ignored and the ego keeps tracking its last choice. Missing proposals are
    replaced by braking to a stop along the route (and flagged invalid in the observation)."""

    def __init__(self, env, n_proposals: int, decision_period: int, proposal_horizon: int,
                 proposer: Callable[[ProposalRequest], np.ndarray] | None = None, **kwargs):
        super().__init__(env)
        self.k = n_proposals
        self.decision_period = decision_period
        self.horizon = proposal_horizon
        if proposer is None:
            from roundabout_env.env.config import ConfigError
            raise ConfigError("action.type='proposal' needs a proposer= (gymnasium.make('SMIRLRoundabout-v0') "
                              "wires the SMIRL sampler, irl.rl.proposals.SamplerProposer)")
        self.proposer = proposer
        self.proposals: np.ndarray | None = None   # (K, H, 2) offered for the next decision
        self.valid = np.zeros(n_proposals, bool)
        self.features = np.zeros((n_proposals, len(PROPOSAL_FEATURES)), np.float32)
        self.decisions = 0
        self.chosen: int | None = None
        self._policy_steps = 0

    def space(self) -> spaces.Discrete:
        return spaces.Discrete(self.k)

    @property
    def vehicle_class(self):
        from roundabout_env.env.vehicles import EgoVehicle
        return EgoVehicle

    def reset(self) -> None:
        """Called at the end of the env's reset: the first proposals are offered with the first observation."""
        self._policy_steps = 0
        self.decisions = 0
        self.chosen = None
        self.propose()

    def propose(self) -> np.ndarray:
        env = self.env
        horizon = self.horizon * env.frames_per_action
        req = env.proposal_request(self.k, horizon)
        out = np.asarray(self.proposer(req), float)
        if out.ndim != 3 or out.shape[0] != self.k or out.shape[2] != 2 or out.shape[1] < 2:
            raise ValueError(f"proposer returned an array of shape {out.shape}, expected ({self.k}, H >= 2, 2)")
        self.valid = np.isfinite(out).all((1, 2))
        if not self.valid.all():
            out[~self.valid] = env.braking_trajectory(out.shape[1])
        self.proposals = out
        self.features = env.proposal_features(out, self.valid, req)
        return out

    def act(self, action) -> None:
        if self._policy_steps % self.decision_period == 0:
            a = int(np.asarray(action).reshape(-1)[0])
            if not 0 <= a < self.k:
                raise ValueError(f"proposal action {a} outside Discrete({self.k})")
            if self.proposals is None:
                self.propose()
            self.controlled_vehicle.track(self.proposals[a])
            self.chosen = a
            self.decisions += 1
        self._policy_steps += 1

    def after_step(self) -> None:
        """Offer the next proposals when the coming step is a decision step (so the policy sees them)."""
        if self._policy_steps % self.decision_period == 0:
            self.propose()


class EgoContinuousAction(ContinuousAction):
    """highway-env's ContinuousAction [acceleration, steering] in [-1, 1]^2, on the env's ego vehicle."""

    @property
    def vehicle_class(self):
        from roundabout_env.env.vehicles import EgoVehicle
        return EgoVehicle

    def to_normalized(self, physical: dict) -> np.ndarray:
        """The [-1, 1] action giving a physical {acceleration, steering} command (inverse of get_action)."""
        a0, a1 = self.acceleration_range
        s0, s1 = self.steering_range
        return np.array([2 * (physical["acceleration"] - a0) / (a1 - a0) - 1,
                         2 * (physical["steering"] - s0) / (s1 - s0) - 1], dtype=np.float32)


def make_action(env, cfg, proposer=None) -> ActionType:
    if cfg.type == "continuous":
        return EgoContinuousAction(env, acceleration_range=tuple(cfg.acceleration_range),
                                   steering_range=tuple(cfg.steering_range))
    return ProposalAction(env, cfg.n_proposals, cfg.decision_period, cfg.proposal_horizon, proposer)
