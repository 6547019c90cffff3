"""Opt-IRL (Kuderer, Gulati and Burgard 2015): Z approximated by the reward-optimal trajectory.

Each iteration solves the forward problem of every training demonstration under the current theta
(baselines.forward: one batched problem, warm-started from the previous iteration's trajectories) and moves
theta along the feature gap. With R = -theta^T c (c = f / scale) the approximate log-likelihood is
R(xi_D) - R(xi_opt) = theta^T (c_opt - c_D), whose gradient (the envelope theorem: xi_opt is optimal, so
its change with theta does not count) is c_opt - c_D: theta_k grows when the optimum incurs more of cost k
than the demonstrations. The paper's "minimizing the updated reward" is, in this project's convention,
maximising it.

That likelihood is not bounded in the scale of theta (it is linear in theta, and theta = 0 makes the optimum
anything), so only the direction is learned: the step has a fixed length relative to |theta| (decaying as
1/sqrt(t)), theta is projected onto theta >= 0 and rescaled to its initial l1 norm, and the iterate with the
smallest gap is returned. The step follows the gap of the data's "fit" fold; the gap of its "val" fold (carved
from the training split, :attr:`irl.data.demonstrations.Demonstration.fold`) picks the iterate returned and
says when to stop: when it is below ``tol``, when it has not improved by ``plateau_tol`` (relative) for
``patience`` iterations, or at the cap of ``max_iter`` iterations, which the history marks (``hit_cap``).
Without a validation fold the fit fold's gap plays its part.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from baselines.forward import ForwardConfig, ForwardProblem, predict_trajectories
from irl.learning.trainer import FitHistory, TrainingData
from irl.model.reward import LinearReward, make_metadata
from roundabout_env.configs import merge_config
from roundabout_env.features import FeatureConfig, feature_array


@dataclass(frozen=True)
class OptIRLConfig:
    theta0: float = 1.0               # initial weight of every feature (normalised units); fixes the l1 norm
    max_iter: int = 100               # the cap on IRL iterations (one batched forward solve each)
    patience: int = 5                 # iterations without a plateau_tol improvement of the validation gap ...
    plateau_tol: float = 0.01         # ... (relative) that end the fit as converged
    validation: bool = True           # steer by the "fit" fold, stop and select on the "val" fold
    first_iterations: int = 40        # L-BFGS iterations of the first forward solve (from constant speed)
    inner_iterations: int = 10        # ... of every later, warm-started one
    learning_rate: float = 0.3        # step length relative to |theta| (decays as 1/sqrt(t))
    tol: float = 1e-3                 # gap |mean c_opt - mean c_D| (normalised units) that counts as matched
    forward: ForwardConfig = field(default_factory=ForwardConfig)

    def __post_init__(self) -> None:
        for name in ("theta0", "learning_rate", "tol", "plateau_tol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"OptIRLConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("max_iter", "first_iterations", "inner_iterations", "patience"):
            if getattr(self, name) < 1:
                raise ValueError(f"OptIRLConfig.{name} must be >= 1, got {getattr(self, name)!r}")


class OptIRL:
    """The trainer: ``fit(TrainingData) -> (LinearReward, FitHistory)``; ``predict`` its own trajectories."""

    def __init__(self, config: OptIRLConfig = OptIRLConfig()):
        self.config = config

    def fit(self, data: TrainingData) -> tuple[LinearReward, FitHistory]:
        cfg, t0 = self.config, time.perf_counter()
        names, scales = tuple(data.names), np.asarray(data.scales)
        demos = list(data.demonstrations)
        c_demo = np.stack([feature_array(d.xy, data.context(d), names, data.feature_config) for d in demos]) / scales
        val = np.array([cfg.validation and d.fold == "val" for d in demos])
        if val.all() or not val.any():   # no validation fold (or nothing else): the fit fold's gap decides
            val = np.zeros(len(demos), dtype=bool)
        problem = ForwardProblem(demos, names, scales, cfg.forward, data.feature_config)
        theta = np.full(len(names), cfg.theta0)
        norm = theta.sum()
        curves: dict[str, list] = {"gap": [], "val_gap": [], "theta": [], "reward_gap": [], "cost_opt": []}
        best, best_gap, since, unevaluated, why = theta.copy(), np.inf, 0, {}, "iteration cap"
        bar = tqdm(range(cfg.max_iter), desc="Opt-IRL", leave=False)
        for it in bar:
            c_opt = problem.solve(theta, cfg.first_iterations if it == 0 else cfg.inner_iterations)
            finite = np.isfinite(c_opt).all(axis=1)
            unevaluated = {demos[i].key: "the forward optimum has non-finite features" for i in np.flatnonzero(~finite)}
            fit, held = finite & ~val, finite & val
            if not fit.any():
                raise ValueError("Opt-IRL: no demonstration's forward problem has a finite solution")
            gap = c_opt[fit].mean(axis=0) - c_demo[fit].mean(axis=0)
            g = float(np.linalg.norm(gap))
            g_val = float(np.linalg.norm(c_opt[held].mean(axis=0) - c_demo[held].mean(axis=0))) if held.any() else g
            curves["gap"].append(g)
            curves["val_gap"].append(g_val)
            curves["theta"].append(theta.copy())
            curves["reward_gap"].append(float((c_opt[fit] - c_demo[fit]).sum(axis=1).mean()))
            curves["cost_opt"].append(c_opt[fit].mean(axis=0))   # mean normalised costs of the optima
            bar.set_postfix(gap=f"{g:.3g}", val_gap=f"{g_val:.3g}")
            since = 0 if g_val < best_gap * (1.0 - cfg.plateau_tol) else since + 1
            if g_val < best_gap:
                best, best_gap = theta.copy(), g_val
            if g_val < cfg.tol:
                why = "gap below tolerance"
                break
            if since >= cfg.patience:
                why = f"validation gap flat for {cfg.patience} iterations"
                break
            step = cfg.learning_rate / np.sqrt(it + 1) * np.linalg.norm(theta) * gap / g
            theta = np.maximum(theta + step, 0.0)
            theta = theta * (norm / theta.sum()) if theta.sum() > 0 else np.full_like(theta, cfg.theta0)
        iterations = len(curves["gap"])
        at_best = int(np.argmin(curves["val_gap"]))
        info: dict[str, Any] = {"best_gap": best_gap, "best_iteration": at_best, "n_validation": int(val.sum()),
                                "cost_demo": dict(zip(names, c_demo.mean(axis=0).tolist())),
                                "cost_opt_at_best": dict(zip(names, curves["cost_opt"][at_best].tolist())),
                                "n_unevaluated": len(unevaluated), "unevaluated": unevaluated,
                                "goal": cfg.forward.goal, "config": asdict(cfg)}
        reward = LinearReward(names, best, scales, metadata=make_metadata("Opt-IRL", gap=best_gap))
        hit_cap = why == "iteration cap"
        history = FitHistory({k: np.asarray(v) for k, v in curves.items()}, iterations, time.perf_counter() - t0,
                             not hit_cap, why, iterations, info, hit_cap=hit_cap, n_dropped=len(unevaluated))
        return reward, history

    def for_protocol(self, goal: str) -> "OptIRL":
        """This trainer for a sampler protocol (irl.sampler.config.GOALS). Opt-IRL is protocol-dependent
        although it reads no samples: the paper's eq. (4) takes Z over the trajectories sharing a
        demonstration's initial *and goal* conditions, and Opt-IRL approximates Z by the optimum of that same
        set, so its forward problem ends at the goal in the paper protocol ("station") and is free in the
        free-end one ("free"). It is therefore fitted once per protocol."""
        return OptIRL(replace(self.config, forward=replace(self.config.forward, goal=goal != "free")))

    def predict(self, reward: LinearReward, demos: Sequence, feature_config: FeatureConfig = FeatureConfig()
                ) -> list[np.ndarray]:
        """Opt-IRL's own prediction: the reward-optimal trajectory from each demonstration's initial state."""
        return predict_trajectories(reward, demos, self.config.forward, feature_config)


def make_opt_irl(overrides: Mapping[str, Any] | None = None) -> OptIRL:
    """The registered factory (``smirl.methods``: Opt-IRL)."""
    return OptIRL(merge_config(OptIRLConfig(), overrides, "Opt-IRL"))
