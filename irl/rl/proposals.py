"""The SMIRL sampler as the proposer of SMIRLRoundabout-v0's ``action.type="proposal"``.

The env asks for K trajectories from the ego's live state (:class:`~roundabout_env.env.actions.ProposalRequest`);
this builds the planning problem of that request (an episode the sampler reads like a demonstration),
samples feasible collision-free trajectories and keeps K of them: spread evenly over their progress
along the route (default) or re-distributed over feature space (paper II-C).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from irl.learning.redistribution import redistribute
from irl.sampler import SamplerConfig, sample
from roundabout_env.env.actions import ProposalRequest
from roundabout_env.env.planning import PlanningProblem
from roundabout_env.features import NID_FEATURES, FeatureContext, feature_array


@dataclass
class SamplerProposer:
    """``proposer=`` callable: one :func:`irl.sampler.sample` call per decision, K of its samples returned.

    ``config``: a SamplerConfig (default: the paper's with fewer local speed samples, as K proposals need
    far fewer than a partition-function estimate). ``selection``: ``"even"`` spreads the K over the samples
    sorted by progress along the route, ``"redistribute"`` draws them uniformly over occupied bins of the
    NID feature space.
    """

    config: SamplerConfig | None = None
    selection: Literal["even", "redistribute"] = "even"
    last_count: int = field(default=0, init=False)   # samples the sampler returned at the last call

    def __post_init__(self) -> None:
        if self.selection not in ("even", "redistribute"):
            raise ValueError(f"selection must be 'even' or 'redistribute', got {self.selection!r}")
        if self.config is None:
            self.config = SamplerConfig().replace(speed={"n_local": 2})

    def __call__(self, request: ProposalRequest) -> np.ndarray:
        problem = PlanningProblem.of(request)
        ss = sample(problem, self.config, request.rng)
        xy = ss.xy[:, 1:]                   # frame 0 is the current state
        self.last_count = len(xy)
        out = np.full((request.k, request.horizon, 2), np.nan)
        if len(xy) == 0:
            return out
        idx = self.pick(problem, ss.xy, request.k, request.rng)
        out[: len(idx)] = xy[idx]
        return out

    def pick(self, problem: PlanningProblem, xy: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        """Indices of at most ``k`` distinct samples of (M, n, 2) ``xy``."""
        m = len(xy)
        if m <= k:
            return np.arange(m)
        if self.selection == "redistribute":
            feats = feature_array(xy, FeatureContext(v_des=problem.v_des), NID_FEATURES)
            return np.unique(redistribute(feats, k, rng))
        s_end = problem.reference.project(xy[:, -1])[0]
        order = np.argsort(s_end, kind="stable")
        return order[np.unique(np.linspace(0, m - 1, k).round().astype(int))]
