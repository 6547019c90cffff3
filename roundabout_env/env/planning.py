"""The proposal side of SMIRLRoundabout-v0 (``action.type="proposal"``): what a proposer is asked (the
ego's state and every agent over the horizon), the planning problem that request is as an episode, the
braking fallback, and the observation rows of K proposals.

The proposer itself is injected (``proposer=``): the SMIRL sampler's (:class:`irl.rl.proposals.SamplerProposer`)
is wired by the registered ``gymnasium.make`` factory, so this package never imports ``irl``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roundabout_env.env.actions import ProposalRequest
from roundabout_env.episode import Agents
from roundabout_env.features import NID_FEATURES, FeatureContext, feature_array
from roundabout_env.kinematics import DT


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """An :class:`~roundabout_env.episode.Episode` for planning ``horizon`` frames from the live state of a
    :class:`ProposalRequest` (what a sampler reads from a demonstration)."""

    key: str
    reference: object
    v_des: float
    length: float
    width: float
    agents: Agents
    initial_state: dict
    n: int
    interaction: None = None   # the other vehicle of an ID pair is one of the agents, with its logged future

    @classmethod
    def of(cls, request: ProposalRequest) -> "PlanningProblem":
        demo = request.demonstration
        valid = np.asarray(request.agents_valid, bool)
        keep = valid.any(1)   # agents absent over the whole horizon are no obstacles
        agents = Agents(np.asarray(request.agents_ids), np.asarray(request.agents_xy),
                        np.nan_to_num(np.asarray(request.agents_heading)), np.nan_to_num(np.asarray(request.agents_speed)),
                        np.asarray(request.agents_length), np.asarray(request.agents_width), valid).subset(keep)
        state = {"xy": np.asarray(request.xy, float), "heading": float(request.heading),
                 "speed": max(float(request.speed), 0.0), "a_lon": float(request.a_lon)}
        return cls(key=f"{demo.key}@{request.frame}", reference=demo.reference, v_des=float(demo.v_des),
                   length=float(demo.length), width=float(demo.width), agents=agents, initial_state=state,
                   n=request.horizon + 1)


class ProposalSupport:
    """Methods of :class:`~roundabout_env.env.roundabout.SMIRLRoundaboutEnv` that serve the proposal action."""

    def proposal_request(self, k: int, horizon: int) -> ProposalRequest:
        """The ego's state and every agent over the next ``horizon`` frames: logged agents from the log,
        IDM-driven ones at constant velocity from their current state."""
        ego, demo, f = self.vehicle, self.demonstration, self.frame
        n = demo.n
        frames = f + np.arange(horizon + 1)
        inside = frames < n
        t = np.minimum(frames, n - 1)
        xy = np.where(inside[None, :, None], self._ag_xy[:, t], np.nan)
        hd = np.where(inside[None], self._ag_heading[:, t], np.nan)
        sp = np.where(inside[None], self._ag_speed[:, t], np.nan)
        valid = self._ag_valid[:, t] & inside[None]
        tau = np.arange(horizon + 1) * DT
        for i, a in self._idm:
            if a.driving:
                if a.finished:
                    valid[i] = False
                    continue
                d = np.array([np.cos(a.heading), np.sin(a.heading)])
                xy[i] = a.position + a.speed * tau[:, None] * d
                hd[i], sp[i], valid[i] = a.heading, a.speed, True
        acc = float(ego.action.get("acceleration", 0.0)) if isinstance(ego.action, dict) else 0.0
        return ProposalRequest(frame=f, xy=ego.position.copy(), heading=float(ego.heading), speed=float(ego.speed),
                               a_lon=acc, k=k, horizon=horizon, demonstration=demo, agents_xy=xy,
                               agents_heading=hd, agents_speed=sp, agents_valid=valid,
                               agents_length=self._ag_length, agents_width=self._ag_width,
                               agents_ids=np.array([a.track_id for a in self.agents], int),
                               rng=self.proposal_rng)

    def braking_trajectory(self, horizon: int, decel: float = 3.0) -> np.ndarray:
        """(horizon, 2): braking to a stop along the route from the ego's state (the fallback proposal)."""
        ego, ref = self.vehicle, self.demonstration.reference
        s0, d0 = (float(x) for x in ref.project(ego.position))
        t = np.arange(1, horizon + 1) * DT
        v = max(float(ego.speed), 0.0)
        stop = v / decel
        s = s0 + np.where(t < stop, v * t - 0.5 * decel * t ** 2, 0.5 * v * stop)
        return ref.frenet_point(s, np.full_like(s, d0))

    def proposal_features(self, proposals: np.ndarray, valid: np.ndarray, request: ProposalRequest) -> np.ndarray:
        """(K, len(PROPOSAL_FEATURES)) observation rows: validity, progress as a fraction of driving the
        horizon at v_des, log(1 + cost feature) of each NID feature, and clearance to the agents' future
        (bumper-ish distance / 20 m, clipped to 1)."""
        ego, demo = self.vehicle, self.demonstration
        k, h, _ = proposals.shape
        xy = np.concatenate([np.broadcast_to(ego.position, (k, 1, 2)), proposals], 1)
        feats = feature_array(xy, FeatureContext(v_des=demo.v_des), NID_FEATURES)
        ref = demo.reference
        s_end = ref.project(proposals[:, -1])[0]
        s_now = float(ref.project(ego.position)[0])
        progress = (np.asarray(s_end) - s_now) / max(demo.v_des * h * DT, 1e-6)
        clearance = np.ones(k)
        m = min(h + 1, request.agents_xy.shape[1])
        if len(request.agents_xy):
            pos = np.where(request.agents_valid[:, :m, None], request.agents_xy[:, :m], np.nan)
            rel = xy[:, None, :m] - pos[None]                                   # (K, A, m, 2)
            d = np.nan_to_num(np.hypot(rel[..., 0], rel[..., 1]), nan=np.inf)
            d = d - request.agents_length[None, :, None] / 2 - ego.LENGTH / 2
            clearance = np.clip(d.min((1, 2)) / 20.0, -1.0, 1.0)
        return np.c_[valid, progress, np.log1p(feats), clearance].astype(np.float32)
