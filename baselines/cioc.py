"""CIOC (Levine and Koltun 2012): maximise the Laplace-approximated likelihood of the demonstrations.

Per demonstration: controls by inverse dynamics of the smoothed positions (baselines.controls), the
expansion g_k, H_k of every feature by autograd once (baselines.expansion), then the likelihood of
baselines.laplace summed over demonstrations and maximised over theta (in log space, so theta >= 0).
The lateral motion is free (two-dimensional controls): no reference path is held fixed.

The Hessians are Gauss-Newton by default (``hessian="gauss-newton"``: positive semi-definite for every
demonstration and theta), with a fixed floor of Levine's regulariser on the control directions the smoothed
features never see, so every -H factors: no demonstration is left out, and theta is fitted by one L-BFGS
run with theta_r = 0 (why, with the measurements: docs/baseline-fits.md). With Levine's exact Hessians
(``hessian="exact"``) his regularisation runs: a feature -theta_r |u|^2 on every control whose weight is
doubled from a small value until every -H factors, then driven to zero by an augmented-Lagrangian loop
(penalty mu theta_r^2 / 2 - lambda theta_r, lambda <- lambda - mu theta_r, mu x10 when theta_r did not
halve), with L-BFGS inside.

theta_r is dimensionless: the regulariser's Hessian is theta_r * unit * D^T D, with ``unit`` the median over
demonstrations of the features' mean curvature along the controls at theta = 1 (Levine's constants
2e-4 and 1e-5 were chosen for rewards of order one; ours are means of normalised costs, far smaller).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal, Mapping, Sequence

import numpy as np
import torch
from scipy.linalg import cho_solve_banded, cholesky_banded
from tqdm import tqdm

from baselines.controls import inverse_dynamics, rollout_error
from baselines.expansion import HALF_BAND, control_log_jacobian, control_regulariser, expand, gauss_newton_expand
from baselines.forward import ForwardConfig, predict_trajectories
from baselines.laplace import BandedBatch, DenseBatch, Expansion, curvature, dense_of, factor
from baselines.lbfgs import minimize_lbfgs, polish_newton
from irl.executor import one_thread
from irl.learning.trainer import FitHistory, TrainingData
from irl.model.reward import LinearReward, make_metadata
from roundabout_env.configs import merge_config
from roundabout_env.features import FeatureConfig, FeatureContext, feature_array, per_step_terms


@dataclass(frozen=True)
class CIOCConfig:
    theta0: float = 1.0           # initial weight of every feature (normalised units)
    reg_start: float = 2e-4       # Levine: the first theta_r tried
    reg_tol: float = 1e-5         # Levine: theta_r below this counts as zero
    max_outer: int = 20           # augmented-Lagrangian iterations
    max_inner: int = 50           # L-BFGS iterations in each
    tau: float = 0.5              # Levine: mu x10 unless theta_r shrank below tau x its previous value
    max_doublings: int = 60
    # A demonstration whose -H factors at theta0 only with theta_r above this (the regulariser 100x the
    # features' own mean curvature) is reported unevaluable instead of setting everyone's theta_r: on FT ID
    # 75% of the training demonstrations need theta_r <= 0.13, the worst 10% 5e3 .. 5e5 (standstill, where
    # v_des's Hessian is strongly indefinite), which left the fit to the regulariser (theta_r stalled at
    # 2.5e3); demonstrations drawn from synthetic sample sets need up to ~10 at theta0 and ~0 at the optimum.
    max_reg: float = 100.0
    # "gauss-newton": each feature's Hessian with the second-order part of its residuals dropped (PSD, see
    # baselines.expansion.gauss_newton_expand); "exact": Levine's, which is indefinite at standstill (where
    # 21 of the 150 FT ID training demonstrations factored only with theta_r > max_reg and were left out) and
    # made the fit hang on round-off (fut_dist 0.65 with one BLAS thread, 7.2 with two, on 30 FT ID pairs)
    hessian: Literal["gauss-newton", "exact"] = "gauss-newton"
    # a fixed prior on the controls (theta_r's regulariser at this weight, never driven to zero): the
    # Savitzky-Golay filter of the features maps 6 directions of each axis's positions to zero acceleration,
    # so without it -H is singular there whatever theta, and the likelihood followed theta_r down to -inf
    reg_floor: float = 1e-6
    banded: bool = True           # exploit the band of H in the free positions (False: always dense)
    # the L-BFGS tolerances of the fit without regulariser (Gauss-Newton), which Newton steps then polish, so
    # that the answer is the optimum's and not the path's (the thread count changes every evaluation's last bits)
    gtol: float = 1e-7
    ftol: float = 1e-13
    forward: ForwardConfig = field(default_factory=ForwardConfig)   # its own predictions (``predict``)

    def __post_init__(self) -> None:
        for name in ("theta0", "reg_start", "reg_tol", "tau", "max_reg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"CIOCConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.max_outer < 1 or self.max_inner < 1:
            raise ValueError("CIOCConfig.max_outer and max_inner must be >= 1")
        if not (self.reg_floor >= 0 and self.gtol > 0 and self.ftol > 0):
            raise ValueError(f"CIOCConfig.reg_floor must be >= 0 and gtol, ftol > 0, got {self.reg_floor!r}, "
                             f"{self.gtol!r}, {self.ftol!r}")
        if self.hessian not in ("gauss-newton", "exact"):
            raise ValueError(f"CIOCConfig.hessian must be 'gauss-newton' or 'exact', got {self.hessian!r}")


def demonstration_expansion(xy: np.ndarray, context: FeatureContext, names: Sequence[str], scales: np.ndarray,
                            feature_config: FeatureConfig = FeatureConfig(), banded: bool = True,
                            hessian: str = "gauss-newton") -> tuple[Expansion, dict]:
    """The expansion of one demonstration in its controls, and figures about it (rollout error ...)."""
    ct = inverse_dynamics(xy)
    head = torch.as_tensor(ct.xy[:2])
    s = torch.as_tensor(np.asarray(scales, dtype=np.float64))

    def terms(q: torch.Tensor) -> torch.Tensor:
        return per_step_terms(torch.cat([head, q.reshape(-1, 2)]), context, names, feature_config) / s

    q = torch.as_tensor(ct.xy[2:]).reshape(-1)
    how = gauss_newton_expand if hessian == "gauss-newton" else expand
    exp, was_banded = how(terms if hessian == "gauss-newton" else (lambda z: terms(z).mean(dim=0)), q,
                          HALF_BAND if banded else None, control_regulariser(ct.n), control_log_jacobian(ct.dim))
    f_raw = feature_array(xy, context, names, feature_config)
    f_exp = feature_array(ct.xy, context, names, feature_config)
    return exp, {"rollout_error_m": rollout_error(ct), "banded": was_banded, "dim": ct.dim,
                 "feature_rel_change": float(np.max(np.abs(f_exp - f_raw) / np.maximum(np.abs(f_raw), 1e-12)))}


class CIOC:
    """The trainer: ``fit(TrainingData) -> (LinearReward, FitHistory)``; ``predict`` its own trajectories."""

    # The fit reads the demonstrations only (a local expansion at each), never the sample sets or the
    # sampler's protocol: the study runner fits it once per kind and scores it under every protocol.
    uses_samples = False

    def __init__(self, config: CIOCConfig = CIOCConfig()):
        self.config = config

    def fit(self, data: TrainingData) -> tuple[LinearReward, FitHistory]:
        with one_thread():   # small tensors: extra threads only contend, and change the sums' order
            return self._fit(data)

    def _fit(self, data: TrainingData) -> tuple[LinearReward, FitHistory]:
        cfg, t0 = self.config, time.perf_counter()
        names, scales = tuple(data.names), np.asarray(data.scales)
        exps, stats, keys, unevaluated = [], [], [], {}
        for demo in tqdm(data.demonstrations, desc="CIOC expansions", leave=False):
            try:
                e, st = demonstration_expansion(demo.xy, data.context(demo), names, scales, data.feature_config,
                                                cfg.banded, cfg.hessian)
            except (ValueError, RuntimeError) as exc:
                unevaluated[demo.key] = f"expansion failed: {exc}"
                continue
            if not (np.isfinite(e.b).all() and np.isfinite(e.a).all()):
                unevaluated[demo.key] = "non-finite gradient or Hessian of the features"
                continue
            exps.append(e)
            stats.append(st)
            keys.append(demo.key)
        if not exps:
            raise ValueError(f"CIOC: no demonstration could be evaluated ({len(unevaluated)} failed: "
                             f"{next(iter(unevaluated.values()), '')})")
        unit = float(np.median([_mean_control_curvature(e) for e in exps]))
        exps = [replace(e, reg=e.reg * unit) for e in exps]
        theta = np.full(len(names), cfg.theta0)
        floor = cfg.reg_floor
        needed_initial = sum(factor(curvature(e, theta, floor)) is None for e in exps)
        curves: dict[str, list] = {"loglik": [], "theta_r": [], "theta": [], "mu": []}
        levine = not (cfg.hessian == "gauss-newton" and needed_initial == 0)
        if not levine:
            total = _Objective(exps, len(names), floor)
            # every -H is positive definite without Levine's regulariser: nothing to drive to zero, one
            # L-BFGS run over log theta to its tolerance (theta_r = 0 throughout)
            theta_r, stalled = 0.0, False
            fun = lambda z: _without_regulariser(total, z)   # noqa: E731
            res = minimize_lbfgs(fun, np.log(theta), max_iter=cfg.max_outer * cfg.max_inner, gtol=cfg.gtol,
                                 ftol=cfg.ftol)
            z, value, polish = polish_newton(fun, res.x) if res.converged else (res.x, res.fun, 0)
            x, iterations, evaluations = np.r_[z, -math.inf], res.iterations, res.evaluations + polish
            curves["loglik"].append(-value / len(exps))
            curves["theta_r"].append(0.0)
            curves["theta"].append(np.exp(z))
            curves["mu"].append(0.0)
        else:
            exps, x, theta_r, res, iterations, evaluations, stalled = self._augmented_lagrangian(
                exps, keys, theta, curves, unevaluated)
        theta = np.exp(x[:-1])
        not_pd_final = sum(factor(curvature(e, theta, floor)) is None for e in exps)
        info: dict[str, Any] = {
            "theta_r": theta_r, "reg_unit": unit, "max_reg": cfg.max_reg, "needed_regularisation": int(needed_initial),
            "not_pd_at_final_theta_without_reg": int(not_pd_final), "n_evaluated": len(exps),
            "n_unevaluated": len(unevaluated), "unevaluated": unevaluated,
            "max_rollout_error_m": float(max(s["rollout_error_m"] for s in stats)),
            "max_feature_rel_change_smoothing": float(max(s["feature_rel_change"] for s in stats)),
            "n_banded": int(sum(s["banded"] for s in stats)), "max_dim": int(max(s["dim"] for s in stats)),
            "theta_r_stalled": stalled, "outer_iterations": len(curves["theta_r"]),
            "config": asdict(cfg)}
        reward = LinearReward(names, theta, scales, metadata=make_metadata("CIOC", theta_r=theta_r))
        converged = bool(theta_r <= cfg.reg_tol and res is not None and res.converged)
        # the cap: every outer iteration of Levine's schedule used without a stall, or the one L-BFGS run's
        # iteration limit; a failed line search or a stall is "not converged", not a cap
        capped = (len(curves["theta_r"]) >= cfg.max_outer and not stalled) if levine else (
            res.message == "iteration limit")
        history = FitHistory({k: np.asarray(v) for k, v in curves.items()}, iterations, time.perf_counter() - t0,
                             converged, res.message if res else "", evaluations, info,
                             hit_cap=not converged and capped, n_dropped=len(unevaluated))
        return reward, history

    def _augmented_lagrangian(self, exps: list[Expansion], keys: list[str], theta: np.ndarray, curves: dict,
                              unevaluated: dict):
        """Levine's schedule: theta_r from the feasibility search, driven to zero (needed with exact Hessians).
        Demonstrations it has to leave out are added to ``unevaluated`` and not in the expansions returned."""
        cfg = self.config
        theta_r, exps, dropped = self._feasible(exps, keys, theta)
        unevaluated.update(dropped)
        total = _Objective(exps, len(theta), cfg.reg_floor)
        x = np.r_[np.log(theta), math.log(theta_r)]
        _, g0 = total(x, 0.0, 0.0)
        mu = float(np.clip(0.1 * np.mean(np.abs(g0)) / theta_r, 1e-2, 1e2))
        lam, prev_r = 0.0, theta_r
        iterations, evaluations, res, stalled = 0, 0, None, False
        bar = tqdm(range(cfg.max_outer), desc="CIOC augmented Lagrangian", leave=False)
        for outer in bar:
            res = minimize_lbfgs(lambda z: total(z, mu, lam), x, max_iter=cfg.max_inner)
            x, iterations, evaluations = res.x, iterations + res.iterations, evaluations + res.evaluations
            theta_r = math.exp(x[-1])
            curves["loglik"].append(-total(x, 0.0, 0.0, gradient=False)[0] / len(exps))
            curves["theta_r"].append(theta_r)
            curves["theta"].append(np.exp(x[:-1]))
            curves["mu"].append(mu)
            bar.set_postfix(theta_r=f"{theta_r:.3g}", loglik=f"{curves['loglik'][-1]:.4g}")
            if theta_r <= cfg.reg_tol and outer >= 1:
                break
            if outer >= 2 and abs(theta_r - prev_r) <= 1e-3 * prev_r:   # stalled on the boundary where some -H
                stalled = True                                          # stops factoring: no smaller theta_r exists
                break
            lam -= mu * theta_r
            if theta_r > cfg.tau * prev_r:
                mu *= 10.0
            prev_r = theta_r
        return exps, x, theta_r, res, iterations, evaluations, stalled

    def _feasible(self, exps: list[Expansion], keys: list[str], theta: np.ndarray
                  ) -> tuple[float, list[Expansion], dict]:
        """Levine's search: theta_r doubled until every -H factors, bisected back, then doubled for safety.
        Demonstrations that no theta_r <= max_reg makes factor are reported and left out."""
        cfg = self.config
        ok = lambda r: [factor(curvature(e, theta, r + cfg.reg_floor)) is not None for e in exps]   # noqa: E731
        good = ok(cfg.max_reg)
        dropped = {k: f"-H not positive definite unless theta_r > max_reg = {cfg.max_reg:.3g} (the regulariser "
                      "would outweigh the features' curvature)" for k, g in zip(keys, good) if not g}
        exps = [e for e, g in zip(exps, good) if g]
        if not exps:
            raise ValueError(f"CIOC: no demonstration's -H factors with theta_r <= max_reg = {cfg.max_reg:.3g}")
        hi = cfg.reg_start
        for _ in range(cfg.max_doublings):
            if hi >= cfg.max_reg or all(ok(hi)):
                break
            hi *= 2.0
        hi = min(hi, cfg.max_reg)
        lo = 0.0 if hi == cfg.reg_start else hi / 2
        while hi - lo > 1e-4 * hi and hi > 2 * cfg.reg_start:      # bisect between the last bad and good
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if all(ok(mid)) else (mid, hi)
        return 2.0 * hi, exps, dropped

    def for_protocol(self, goal: str) -> "CIOC":
        """This trainer for a sampler protocol (irl.sampler.config.GOALS): the fit is the same under every
        protocol (``uses_samples = False``), the own prediction is not: it ends at the demonstration's goal in
        the paper protocol ("station") and is free in the free-end one, as Opt-IRL's forward problem."""
        return CIOC(replace(self.config, forward=replace(self.config.forward, goal=goal != "free")))

    def predict(self, reward: LinearReward, demos: Sequence, feature_config: FeatureConfig = FeatureConfig()
                ) -> list[np.ndarray]:
        """CIOC's own prediction: the reward-optimal trajectory from each demonstration's initial state
        (to its goal or free, as ``config.forward.goal`` says: see :meth:`for_protocol`)."""
        return predict_trajectories(reward, demos, self.config.forward, feature_config)


class _Objective:
    """-sum_i L_i + mu theta_r^2 / 2 - lambda theta_r over x = (log theta, log theta_r), with its gradient;
    the likelihoods see the regulariser at theta_r + floor. The expansions are evaluated in batches of
    similar size (sorted by band width and dimension)."""

    def __init__(self, exps: list[Expansion], n_features: int, floor: float = 0.0, batch: int = 64):
        self.floor = floor
        banded = [e for e in exps if e.a.shape[1] < e.dim]
        dense = [e for e in exps if e.a.shape[1] == e.dim]    # a non-banded feature: batched dense LAPACK
        self.batches = []
        for kind, group in ((BandedBatch, banded), (DenseBatch, dense)):
            order = sorted(range(len(group)), key=lambda i: group[i].dim)
            self.batches += [kind.of([group[i] for i in order[k:k + batch]]) for k in range(0, len(order), batch)]
        self.f = n_features

    def __call__(self, x: np.ndarray, mu: float, lam: float, gradient: bool = True) -> tuple[float, np.ndarray]:
        if np.max(x) > 700.0:   # a line-search trial beyond exp's range: treated as "step too long"
            return math.inf, np.zeros_like(x)
        theta, theta_r = np.exp(x[:-1]), math.exp(x[-1])
        value, g_theta, g_r = 0.0, np.zeros(self.f), 0.0
        for batch in self.batches:
            v, gt, gr = batch.loglik(theta, theta_r + self.floor, gradient)
            if not np.isfinite(v).all():
                return math.inf, np.zeros_like(x)
            value += v.sum()
            g_theta += gt.sum(axis=0)
            g_r += gr.sum()
        obj = -value + 0.5 * mu * theta_r ** 2 - lam * theta_r
        grad = np.r_[-g_theta * theta, (-g_r + mu * theta_r - lam) * theta_r]
        return obj, grad


def _without_regulariser(total: "_Objective", z: np.ndarray) -> tuple[float, np.ndarray]:
    """The objective over log theta alone, theta_r = 0 (exp(-inf))."""
    value, grad = total(np.r_[z, -math.inf], 0.0, 0.0)
    return value, grad[:-1]


def _mean_control_curvature(e: Expansion) -> float:
    """tr(A R^-1) / d at theta = 1: the features' mean curvature along the controls (R = D^T D)."""
    r_chol = cholesky_banded(_trim(e.reg), lower=True)
    a = dense_of(e.a.sum(axis=0))
    return float(np.trace(cho_solve_banded((r_chol, True), a)) / e.dim)


def _trim(band: np.ndarray) -> np.ndarray:
    nz = np.flatnonzero(np.abs(band).max(axis=1) > 0)
    return band[: nz.max() + 1]


def make_cioc(overrides: Mapping[str, Any] | None = None) -> CIOC:
    """The registered factory (``smirl.methods``: CIOC)."""
    return CIOC(merge_config(CIOCConfig(), overrides, "CIOC"))
