"""The SMIRL sampler as the proposer of ``action.type="proposal"``: trajectories from the ego's current state.

The sampler works on a Demonstration (initial state, route reference, agents over the horizon); the env
builds one per decision from the live state (:class:`PlanningProblem`), the sampler proposes feasible
collision-free trajectories, and K of them are kept: spread evenly over their progress along the
route (default) or re-distributed over feature space (paper II-C). ``irl`` is imported lazily here, so
``roundabout_env`` keeps working without it for injected proposers.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np

from roundabout_env.env.features import NUMPY_FEATURES, batch_features


@dataclass(frozen=True, eq=False)
class _PlanAgents:
    ids: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    length: np.ndarray
    width: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """The Demonstration attributes irl.sampler.sample reads, for planning ``horizon`` frames from now."""

    key: str
    reference: object
    v_des: float
    length: float
    width: float
    agents: _PlanAgents
    initial_state: dict
    n: int
    interaction: None = None   # the other vehicle of an ID pair is one of the agents, with its logged future

    @classmethod
    def of(cls, request) -> "PlanningProblem":
        demo = request.demonstration
        valid = np.asarray(request.agents_valid, bool)
        keep = valid.any(1)   # agents absent over the whole horizon are no obstacles
        agents = _PlanAgents(np.asarray(request.agents_ids)[keep], np.asarray(request.agents_xy)[keep],
                             np.nan_to_num(np.asarray(request.agents_heading)[keep]),
                             np.nan_to_num(np.asarray(request.agents_speed)[keep]),
                             np.asarray(request.agents_length)[keep], np.asarray(request.agents_width)[keep],
                             valid[keep])
        state = {"xy": np.asarray(request.xy, float), "heading": float(request.heading),
                 "speed": max(float(request.speed), 0.0), "a_lon": float(request.a_lon)}
        return cls(key=f"{demo.key}@{request.frame}", reference=demo.reference, v_des=float(demo.v_des),
                   length=float(demo.length), width=float(demo.width), agents=agents, initial_state=state,
                   n=request.horizon + 1)


@dataclass
class SamplerProposer:
    """``proposer=`` callable: one ``irl.sampler.sample`` call per decision, K of its samples returned.

    ``config``: an ``irl.sampler.SamplerConfig`` (default: the free-end protocol with fewer local speed
    samples, as K proposals need far fewer than a partition-function estimate). ``selection``: ``"even"`` spreads
    the K over the samples sorted by progress along the route, ``"redistribute"`` draws them uniformly
    over occupied bins of the NID feature space.
    """

    config: object = None
    selection: Literal["even", "redistribute"] = "even"
    last_count: int = field(default=0, init=False)   # samples the sampler returned at the last call

    @cached_property
    def _config(self):
        from irl.sampler import SamplerConfig
        # free end: a policy's proposals cannot know where the recorded driver got to (the goal of the
        # paper's protocol is the demonstration's future)
        return self.config if self.config is not None else SamplerConfig().replace(goal="free", speed={"n_local": 2})

    def __call__(self, request) -> np.ndarray:
        from irl.sampler import sample
        problem = PlanningProblem.of(request)
        ss = sample(problem, self._config, request.rng)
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
            from irl.learning.redistribution import redistribute
            return np.unique(redistribute(batch_features(xy, problem.v_des, NUMPY_FEATURES), k, rng))
        if self.selection != "even":
            raise ValueError(f"selection must be 'even' or 'redistribute', got {self.selection!r}")
        s_end = problem.reference.project(xy[:, -1])[0]
        order = np.argsort(s_end, kind="stable")
        return order[np.unique(np.linspace(0, m - 1, k).round().astype(int))]
