"""The forward problem of Opt-IRL (and the baselines' own predictions): the reward-optimal trajectory of
every demonstration from its initial state over its horizon, all demonstrations in one tensor problem.

Parameterisation along the demonstration's route (Frenet s, d on its reference path):
- longitudinal: one acceleration per step, a_t = lo + (hi - lo) sigmoid(z_t) inside the sampler's limits
  [-a_dec_max, a_acc_max] (irl.sampler.config.SpeedConfig); speed v_(t+1) = v_t + a_t dt from the initial
  speed, a quadratic penalty keeps it >= 0 and the arc length only grows (s_(t+1) = s_t + relu(v) dt);
- lateral: the offset d(t) = d0 + B(t) c: a natural cubic spline through knots every 2 s, zero at
  t = 0 (the initial offset is kept); |d - d0| beyond ``max_lateral_offset`` is penalised quadratically (a
  tanh bound was tried: saturated, it lets the offset jump, and SG velocities turn the jump into speed);
- goal (paper protocol, ``goal=True``): the final station within ``goal_tolerance`` of the demonstration's
  final station along its route, as a quadratic penalty beyond the tolerance, as the sampler's default
  ``goal="station"`` protocol; ``goal=False`` matches its free-end protocol (``goal="free"``).

Variables of all M demonstrations are padded to the longest horizon (masked); the rollout, route mapping and
penalties are batched; the features (roundabout_env.features, the one implementation) are evaluated per
group of demonstrations sharing a horizon and context (their API takes one context per batch). L-BFGS
(torch) optimises everything jointly; the problem is separable, so this equals M independent solves.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Sequence

import numpy as np
import torch
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d

from irl.executor import one_thread
from irl.sampler.config import SpeedConfig
from irl.sampler.paths import extend_reference
from roundabout_env.features import FeatureConfig, FeatureContext, compute_features
from roundabout_env.kinematics import DT
from roundabout_env.reference import ReferencePath

_T = torch.float64


@dataclass(frozen=True)
class ForwardConfig:
    lateral_knot_interval: float = 2.0   # s between the spline knots of the lateral offset (at least one)
    max_lateral_offset: float = 1.5   # m from the initial offset ...
    lateral_weight: float = 10.0      # ... penalty per m^2 beyond it, summed over steps
    goal: bool = True                 # paper protocol: end at the demonstration's final station ...
    goal_tolerance: float = 2.0       # m ... within this
    goal_weight: float = 1.0          # penalty per m^2 beyond the tolerance (reward units)
    speed_weight: float = 10.0        # penalty per (m/s)^2 of negative speed, summed over steps
    limits: SpeedConfig = field(default_factory=SpeedConfig)   # a_acc_max, a_dec_max
    iterations: int = 200             # L-BFGS iterations of one solve from scratch (predictions)
    # The route is followed along a smoothed copy of the reference path: lanelet centrelines are polylines
    # whose kinks (linearly interpolated) gave the optimum 20x the demonstrations' jerk and 6x their a_lat.
    route_smoothing: float = 2.0      # m, Gaussian sigma along the path
    route_step: float = 0.25          # m between the stations of the smoothed path

    def __post_init__(self) -> None:
        if not self.lateral_knot_interval > 0:
            raise ValueError(f"ForwardConfig.lateral_knot_interval must be > 0, got {self.lateral_knot_interval!r}")
        for name in ("max_lateral_offset", "lateral_weight", "goal_tolerance", "goal_weight", "speed_weight"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"ForwardConfig.{name} must be >= 0, got {getattr(self, name)!r}")


def smooth_route(ref: ReferencePath, sigma: float, step: float) -> ReferencePath:
    """The reference path smoothed (Gaussian along its arc length) and resampled every ``step`` metres by a
    cubic spline, so that positions interpolated along it have continuous heading and curvature."""
    xy = gaussian_filter1d(ref.xy, sigma / max(np.diff(ref.s).mean(), 1e-6), axis=0, mode="nearest") if sigma > 0 else ref.xy
    grid = np.arange(0.0, ref.length, step)
    fine = CubicSpline(ref.s, xy, axis=0)(grid)
    left, right = ref.width_at(grid)
    return ReferencePath(fine, left, right, ref.lanelet_ids)


@lru_cache(maxsize=256)
def _lateral_basis(n: int, knots: int) -> torch.Tensor:
    """(N, K) natural cubic spline basis in time, zero at t = 0."""
    t_k = np.linspace(0.0, (n - 1) * DT, knots + 1)
    values = np.vstack([np.zeros(knots), np.eye(knots)])
    return torch.as_tensor(CubicSpline(t_k, values, bc_type="natural")(np.arange(n) * DT), dtype=_T)


class ForwardProblem:
    """The padded problem of M demonstrations; ``solve(weights, iterations)`` keeps its variables (warm start)."""

    def __init__(self, demos: Sequence, names: Sequence[str], scales: np.ndarray, config: ForwardConfig = ForwardConfig(),
                 feature_config: FeatureConfig = FeatureConfig()):
        if not demos:
            raise ValueError("the forward problem needs at least one demonstration")
        self.demos, self.names, self.cfg, self.fcfg = list(demos), tuple(names), config, feature_config
        self.scales = torch.as_tensor(np.asarray(scales, dtype=np.float64))
        lim = config.limits
        self.n = np.array([d.n for d in self.demos])
        m, n_max = len(self.demos), int(self.n.max())
        self.mask = torch.as_tensor(np.arange(n_max)[None] < self.n[:, None])           # (M, Nmax)
        s0, d0, v0, s_goal, refs = [], [], [], [], []
        for d in self.demos:
            init = d.initial_state
            s_a, _ = d.reference.project(np.stack([init["xy"], d.kin.xy[-1]]))
            reach = max(lim.speed_limit_factor * d.v_des, init["speed"] + lim.initial_speed_margin) * d.duration
            ref = smooth_route(extend_reference(d.reference, s_a[0] + reach + 10.0), config.route_smoothing,
                               config.route_step)
            s_a, d_a = ref.project(np.stack([init["xy"], d.kin.xy[-1]]))
            refs.append(ref)
            s0.append(s_a[0]), d0.append(d_a[0]), v0.append(init["speed"]), s_goal.append(s_a[1])
        r_max = max(len(r.s) for r in refs)
        pad = lambda a: np.r_[a, np.full(r_max - len(a), a[-1])]                        # noqa: E731
        # padded stations continue past the end (strictly increasing for searchsorted)
        self.ref_s = torch.as_tensor(np.stack([np.r_[r.s, r.s[-1] + 1.0 + np.arange(r_max - len(r.s))] for r in refs]))
        self.ref_x = torch.as_tensor(np.stack([pad(r.xy[:, 0]) for r in refs]))
        self.ref_y = torch.as_tensor(np.stack([pad(r.xy[:, 1]) for r in refs]))
        self.ref_h = torch.as_tensor(np.stack([pad(r.heading) for r in refs]))
        self.s0, self.d0, self.v0, self.s_goal = (torch.as_tensor(np.asarray(a, dtype=np.float64))
                                                  for a in (s0, d0, v0, s_goal))
        self.lo, self.hi = -lim.a_dec_max, lim.a_acc_max
        knots = np.maximum(1, np.round((self.n - 1) * DT / config.lateral_knot_interval)).astype(int)
        self.basis = torch.zeros(m, n_max, int(knots.max()), dtype=_T)       # unused knots stay zero columns
        for i, (k, nk) in enumerate(zip(self.n, knots)):
            self.basis[i, :k, :nk] = _lateral_basis(int(k), int(nk))
        z0 = float(np.log(-self.lo / self.hi))                                           # a = 0: constant speed
        self.z = torch.full((m, n_max - 1), z0, dtype=_T)
        self.c = torch.zeros(m, int(knots.max()), dtype=_T)
        self.contexts = [FeatureContext.of(d) for d in self.demos]
        groups: dict = {}
        for i, d in enumerate(self.demos):
            key = (d.n, d.v_des) if d.interaction is None else ("demo", i)
            groups.setdefault(key, []).append(i)
        self.groups = [torch.as_tensor(g) for g in groups.values()]

    def trajectories(self, z: torch.Tensor, c: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Positions (M, Nmax, 2), speeds (M, Nmax), final stations (M,) and lateral moves (M, Nmax)."""
        a = self.lo + (self.hi - self.lo) * torch.sigmoid(z)
        v = torch.cat([self.v0[:, None], self.v0[:, None] + DT * torch.cumsum(a, dim=1)], dim=1)
        s = torch.cat([self.s0[:, None], self.s0[:, None] + DT * torch.cumsum(torch.relu(v[:, :-1]), dim=1)], dim=1)
        lateral = torch.einsum("mnk,mk->mn", self.basis, c)
        d = self.d0[:, None] + lateral
        idx = torch.clamp(torch.searchsorted(self.ref_s, s.detach().contiguous()), 1, self.ref_s.shape[1] - 1)
        s_a, s_b = self.ref_s.gather(1, idx - 1), self.ref_s.gather(1, idx)
        frac = (s - s_a) / (s_b - s_a)
        lerp = lambda r: r.gather(1, idx - 1) + frac * (r.gather(1, idx) - r.gather(1, idx - 1))  # noqa: E731
        h = lerp(self.ref_h)
        xy = torch.stack([lerp(self.ref_x) - torch.sin(h) * d, lerp(self.ref_y) + torch.cos(h) * d], dim=-1)
        last = torch.as_tensor(self.n - 1)
        return xy, v, s.gather(1, last[:, None])[:, 0], lateral

    def costs(self, xy: torch.Tensor) -> torch.Tensor:
        """(M, F) normalised cost features f / scale of the padded positions (each on its own horizon)."""
        out = torch.zeros(len(self.demos), len(self.names), dtype=_T)
        parts = []
        for g in self.groups:
            n = int(self.n[g[0]])
            f = compute_features(xy[g, :n], self.contexts[int(g[0])], self.names, self.fcfg)
            parts.append((g, f / self.scales))
        for g, f in parts:
            out = out.index_put((g,), f)
        return out

    def objective(self, weights: torch.Tensor, z: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(sum over demonstrations of the penalised negative reward, (M, F) costs)."""
        xy, v, s_end, lateral = self.trajectories(z, c)
        cost = self.costs(xy)
        total = (cost @ weights).sum()
        total = total + self.cfg.speed_weight * (torch.relu(-v) ** 2 * self.mask).sum()
        excess = torch.relu(lateral.abs() - self.cfg.max_lateral_offset)
        total = total + self.cfg.lateral_weight * (excess ** 2 * self.mask).sum()
        if self.cfg.goal:
            total = total + self.cfg.goal_weight * (torch.relu((s_end - self.s_goal).abs() - self.cfg.goal_tolerance) ** 2).sum()
        return total, cost

    def solve(self, theta: np.ndarray, iterations: int) -> np.ndarray:
        """Optimise the trajectories for weights ``theta`` from the current variables; (M, F) costs at the end."""
        weights = torch.as_tensor(np.asarray(theta, dtype=np.float64))
        z, c = self.z.clone().requires_grad_(True), self.c.clone().requires_grad_(True)
        opt = torch.optim.LBFGS([z, c], lr=1.0, max_iter=iterations, history_size=20, line_search_fn="strong_wolfe",
                                tolerance_grad=1e-9, tolerance_change=1e-12)

        def closure():
            opt.zero_grad()
            value, _ = self.objective(weights, z, c)
            value.backward()
            return value

        with one_thread():   # many small tensors: extra threads only contend, and change the sums' order
            opt.step(closure)
            with torch.no_grad():
                self.z, self.c = z.detach(), c.detach()
                _, cost = self.objective(weights, self.z, self.c)
        return cost.numpy()

    def positions(self) -> list[np.ndarray]:
        with torch.no_grad():
            xy = self.trajectories(self.z, self.c)[0].numpy()
        return [xy[i, :k].copy() for i, k in enumerate(self.n)]


def predict_trajectories(reward, demos: Sequence, config: ForwardConfig = ForwardConfig(),
                         feature_config: FeatureConfig = FeatureConfig()) -> list[np.ndarray]:
    """The reward-optimal (N_i, 2) trajectory of each demonstration under a LinearReward (its method's own
    prediction, the protocol of the baselines' authors)."""
    problem = ForwardProblem(demos, reward.names, reward.scales_array, config, feature_config)
    problem.solve(reward.theta_array, config.iterations)
    return problem.positions()
