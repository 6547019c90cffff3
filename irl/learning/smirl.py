"""SMIRL: sampling-based maximum-entropy IRL on precomputed feature arrays (paper section II-A, Algorithm 1).

Convention (see irl.model.reward): features are costs, g = f / scale, R = -theta^T g with theta >= 0. The
objective maximised is

    L(theta) = mean_i [ beta R(xi_i) - log( exp(beta R(xi_i)) + sum_m exp(beta R(tau_im)) ) ] - l1 ||theta||_1

(the demonstration is part of its own partition sum by default, which keeps L <= 0 and bounded: a
demonstration that beats all its samples cannot drive L to +infinity). L is concave in theta (a sum of
linear terms minus log-sum-exps of linear functions), and with theta >= 0 the l1 term is linear, so a bounded
quasi-Newton method (L-BFGS-B) finds the optimum in tens of iterations. Its gradient is

    dL/dtheta = beta (f_tilde - f_bar) - l1,   f_bar = mean_i g(xi_i),  f_tilde = mean_i E_{p_i}[g]

with p_i the softmax over the partition set of demonstration i; ||f_bar - f_tilde||_2 is the paper's
feature-matching gap (Algorithm 1), reported in normalised feature units. Algorithm 1's own plain gradient
ascent is offered as ``optimizer="gradient"`` (projected onto theta >= 0). Algorithm 1 prints an extra 1/K
inside f_tilde; softmax weights already sum to one, so that factor is a typo and is not applied.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any, Literal, Mapping, Sequence

import numpy as np
from scipy.optimize import minimize

from irl.executor import one_thread
from irl.learning.trainer import FitHistory, TrainingData, register_method
from irl.model.reward import LinearReward, make_metadata
from roundabout_env.configs import merge_config
from roundabout_env.features import fit_scales


@dataclass(frozen=True)
class SMIRLConfig:
    """Hyper-parameters of the SMIRL fit. Defaults follow the paper where it gives a value (beta = 1,
    demonstration in its partition sum as in its likelihood metric, eq. of section III-D)."""

    # l1 penalty on theta (paper: "an additional l1 regularization"). 5-fold CV over the training split, paper
    # protocol (benchmarks/bench_ablations.py --cv 5, rows "l1 0" and "l1 0.01", run when the sampler defaults were
    # station +-2.5 m, final speed free and one racing line): NID MED 0.284 at 1e-3, 0.279 at 0 and at 0.01; ID
    # 0.110, 0.110, 0.129; known-reward NID min 0.963, 0.963, 0.664. Re-measured on ID under the goal and racing-line
    # defaults (ID station band +-1 m, before interaction_goal_tolerance; rows "l1 0", "l1 0.01", "l1 0.1"): ID MED
    # 0.078 ± 0.005 at 1e-3, paired ΔMED +0.004 ± 0.002 at 0, +0.002 ± 0.001 at 0.01, +0.006 ± 0.003 at 0.1.
    l1: float = 1e-3
    beta: float = 1.0                     # Boltzmann rationality (paper: beta = 1)
    include_demo_in_partition: bool = True
    optimizer: Literal["lbfgs", "gradient"] = "lbfgs"
    max_iter: int = 1000
    tol: float = 1e-9                     # L-BFGS-B ftol/gtol; gradient: stop when the projected step < tol
    epsilon: float = 1e-4                 # Algorithm 1: stop when ||f_bar - f_tilde||_2 < epsilon (gradient)
    learning_rate: float = 10.0           # Algorithm 1's alpha (normalised features: Hessian eigenvalues << 1)
    theta0: float = 1.0                   # initial weight of every feature

    def __post_init__(self) -> None:
        if self.optimizer not in ("lbfgs", "gradient"):
            raise ValueError(f"optimizer must be 'lbfgs' or 'gradient', got {self.optimizer!r}")
        for name in ("l1", "tol", "epsilon", "theta0"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("beta", "learning_rate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {self.max_iter!r}")


@dataclass(frozen=True, eq=False)
class _Problem:
    """Normalised arrays of a fit, with the demonstration prepended to its partition set if configured."""

    g_demo: np.ndarray        # (M, F)
    g_part: np.ndarray        # (M, K', F), zeros where invalid
    valid: np.ndarray         # (M, K') bool
    bias: np.ndarray          # (M, K') 0 where valid, -inf where not (added to the logits)
    g_fm: np.ndarray          # (F, M*K') g_part feature-major
    g_bar: np.ndarray         # (F,)
    beta: float
    l1: float

    def evaluate(self, theta: np.ndarray) -> tuple[float, np.ndarray, float, np.ndarray]:
        """Objective L, its gradient, the feature gap and the per-demonstration log-likelihoods (M,)."""
        b = self.beta
        r_demo = -b * (self.g_demo @ theta)                                 # (M,)
        m, k, _ = self.g_part.shape
        # Feature-major (F, M*K') contractions: a few contiguous rows, 2-5x faster than (M, K', F) @ theta.
        logits = (-b * np.einsum("fn,f->n", self.g_fm, theta)).reshape(m, k) + self.bias  # (M, K')
        top = logits.max(axis=1, keepdims=True)
        w = np.exp(logits - top)                                            # 0 where invalid
        z = w.sum(axis=1, keepdims=True)
        loglik = r_demo - (top[:, 0] + np.log(z[:, 0]))
        p = w / z
        f_tilde = np.einsum("n,fn->f", p.reshape(-1), self.g_fm) / m
        diff = f_tilde - self.g_bar
        obj = float(loglik.mean() - self.l1 * theta.sum())
        grad = b * diff - self.l1
        return obj, grad, float(np.linalg.norm(diff)), loglik


def _prepare(
    f_demo: np.ndarray,
    f_samples: np.ndarray,
    mask: np.ndarray | None,
    names: Sequence[str],
    scales: Sequence[float] | np.ndarray | None,
    config: SMIRLConfig,
) -> tuple[_Problem, np.ndarray]:
    f_demo = np.asarray(f_demo, dtype=np.float64)
    f_samples = np.asarray(f_samples, dtype=np.float64)
    if f_demo.ndim != 2:
        raise ValueError(f"f_demo must be (M, F), got shape {f_demo.shape}")
    m, nf = f_demo.shape
    if f_samples.ndim != 3 or f_samples.shape[0] != m or f_samples.shape[2] != nf:
        raise ValueError(f"f_samples must be (M={m}, K, F={nf}), got shape {f_samples.shape}")
    if len(names) != nf:
        raise ValueError(f"{len(names)} feature names for {nf} feature columns: {tuple(names)}")
    k = f_samples.shape[1]
    if mask is None:
        valid = np.ones((m, k), dtype=bool)
    else:
        valid = np.asarray(mask)
        if valid.shape != (m, k) or valid.dtype != bool:
            raise ValueError(f"mask must be a bool array of shape {(m, k)}, got {valid.dtype} {valid.shape}")
    if not np.isfinite(f_demo).all():
        bad = np.flatnonzero(~np.isfinite(f_demo).all(axis=1))
        raise ValueError(f"non-finite demonstration features for demonstration(s) {bad[:10].tolist()}")
    bad = np.flatnonzero((valid & ~np.isfinite(f_samples).all(axis=2)).any(axis=1))
    if bad.size:
        raise ValueError(f"non-finite features in valid samples of demonstration(s) {bad[:10].tolist()} "
                         "(mask them out)")
    if not config.include_demo_in_partition:
        empty = np.flatnonzero(~valid.any(axis=1))
        if empty.size:
            raise ValueError(f"demonstration(s) {empty[:10].tolist()} have no valid sample and the "
                             "demonstration is not in its partition sum")
    if scales is None:
        scales = fit_scales(f_demo)
    scales = np.asarray(scales, dtype=np.float64)
    if scales.shape != (nf,) or not (np.isfinite(scales).all() and (scales > 0).all()):
        raise ValueError(f"scales must be {nf} finite positive numbers, got {scales}")

    g_demo = f_demo / scales
    g_samp = np.where(valid[..., None], f_samples / scales, 0.0)
    if config.include_demo_in_partition:
        g_part = np.concatenate([g_demo[:, None, :], g_samp], axis=1)
        valid = np.concatenate([np.ones((m, 1), dtype=bool), valid], axis=1)
    else:
        g_part = g_samp
    problem = _Problem(g_demo=g_demo, g_part=np.ascontiguousarray(g_part), valid=valid,
                       bias=np.where(valid, 0.0, -np.inf),
                       g_fm=np.ascontiguousarray(g_part.reshape(-1, nf).T),
                       g_bar=g_demo.mean(axis=0), beta=float(config.beta), l1=float(config.l1))
    return problem, scales


class SMIRL:
    """Sampling-based maximum-entropy IRL with a linear reward over cost features (a
    :class:`~irl.learning.trainer.Trainer`)."""

    def __init__(self, config: SMIRLConfig | None = None):
        self.config = config if config is not None else SMIRLConfig()

    def fit(self, data: TrainingData, metadata: dict[str, Any] | None = None) -> tuple[LinearReward, FitHistory]:
        """Fit on the training data's (re-distributed) feature arrays with its scales."""
        sf = data.arrays()
        meta = {"split_keys": sf.keys, **(metadata or {})}
        with one_thread():   # the same theta whatever the machine's thread count (see one_thread)
            return self.fit_arrays(sf.f_demo, sf.f_samples, sf.mask, sf.names, data.scales, metadata=meta)

    def fit_arrays(
        self,
        f_demo: np.ndarray,
        f_samples: np.ndarray,
        mask: np.ndarray | None,
        names: Sequence[str],
        scales: Sequence[float] | np.ndarray | None,
        *,
        theta0: np.ndarray | None = None,
        metadata: dict[str, Any] | None = None,
    ) -> tuple[LinearReward, FitHistory]:
        """Fit theta on raw feature arrays.

        f_demo (M, F) demonstration features; f_samples (M, K, F) the sample set of each demonstration;
        mask (M, K) bool, True for a real sample (None: all real); names the F feature names; scales the
        per-feature normalizers (None: ``fit_scales(f_demo)``). Returns the reward (theta in normalised
        units, the scales inside) and the learning curves "objective", "gap" and "theta".
        """
        cfg = self.config
        problem, scales = _prepare(f_demo, f_samples, mask, names, scales, cfg)
        nf = problem.g_demo.shape[1]
        if theta0 is None:
            theta = np.full(nf, float(cfg.theta0))
        else:
            theta = np.asarray(theta0, dtype=np.float64).reshape(-1)
            if theta.shape != (nf,) or not (np.isfinite(theta).all() and (theta >= 0).all()):
                raise ValueError(f"theta0 must be {nf} finite non-negative numbers, got {theta0}")
            theta = theta.copy()

        t0 = time.perf_counter()
        if cfg.optimizer == "lbfgs":
            theta, curve, n_eval, converged, message = self._lbfgs(problem, theta)
        else:
            theta, curve, n_eval, converged, message = self._gradient(problem, theta)
        wall = time.perf_counter() - t0

        objective = np.array([c[0] for c in curve])
        # theta >= 0: a weight held at 0 while the likelihood alone (l1 aside) still pulls it below 0 is
        # at its bound (the unconstrained optimum is negative), not a finding that the feature is unused
        _, grad, _, _ = problem.evaluate(np.maximum(theta, 0.0))
        active = [n for n, t, g in zip(names, theta, grad + problem.l1) if t <= 0.0 and g < 0.0]
        history = FitHistory(
            curves={"objective": objective, "gap": np.array([c[1] for c in curve]),
                    "theta": np.array([c[2] for c in curve])},
            iterations=len(curve) - 1,
            wall_time=wall,
            converged=converged,
            message=message,
            n_evaluations=n_eval,
            info={"optimizer": cfg.optimizer},
        )
        meta = make_metadata(
            "smirl",
            config=asdict(cfg),
            n_demonstrations=int(problem.g_demo.shape[0]),
            n_samples=int(problem.valid.sum() - (problem.g_demo.shape[0] if cfg.include_demo_in_partition else 0)),
            objective=float(objective[-1]),
            feature_gap=float(history.curves["gap"][-1]),
            iterations=history.iterations,
            converged=converged,
            active_bounds=active,
        )
        meta.update(metadata or {})
        reward = LinearReward(names=tuple(names), theta=np.maximum(theta, 0.0), scales=scales, metadata=meta)
        return reward, history

    def _lbfgs(self, problem: _Problem, theta: np.ndarray):
        cfg = self.config
        cache: dict[bytes, tuple[float, np.ndarray, float]] = {}
        n_eval = 0

        def evaluate(x: np.ndarray) -> tuple[float, np.ndarray, float]:
            nonlocal n_eval
            key = x.tobytes()
            if key not in cache:
                n_eval += 1
                obj, grad, gap, _ = problem.evaluate(x)
                cache.clear()  # the callback asks for the last accepted point only
                cache[key] = (obj, grad, gap)
            return cache[key]

        def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
            obj, grad, _ = evaluate(x)
            return -obj, -grad

        obj, _, gap = evaluate(theta)
        curve = [(obj, gap, theta.copy())]

        def callback(intermediate_result) -> None:
            x = np.asarray(intermediate_result.x, dtype=np.float64)
            o, _, g = evaluate(x)
            curve.append((o, g, x.copy()))

        res = minimize(fun, theta, jac=True, method="L-BFGS-B", bounds=[(0.0, None)] * len(theta),
                       callback=callback,
                       options={"maxiter": cfg.max_iter, "ftol": cfg.tol, "gtol": cfg.tol})
        x = np.asarray(res.x, dtype=np.float64)
        if not np.array_equal(x, curve[-1][2]):  # scipy may return a point the callback did not see
            o, _, g = evaluate(x)
            curve.append((o, g, x.copy()))
        return x, curve, n_eval, bool(res.success), str(res.message)

    def _gradient(self, problem: _Problem, theta: np.ndarray):
        """Algorithm 1: theta += alpha (gradient), projected onto theta >= 0. Stops when the feature gap is
        below epsilon (the paper's test) or, since the l1 term and active bounds keep the gap from
        vanishing, when the projected step per unit learning rate falls below tol (stationarity)."""
        cfg = self.config
        alpha = cfg.learning_rate
        obj, grad, gap, _ = problem.evaluate(theta)
        curve = [(obj, gap, theta.copy())]
        n_eval = 1
        converged, message = False, f"reached max_iter={cfg.max_iter}"
        if gap < cfg.epsilon:
            return theta, curve, n_eval, True, f"feature gap {gap:.3g} < epsilon"
        for _ in range(cfg.max_iter):
            new = np.maximum(theta + alpha * grad, 0.0)
            step = float(np.linalg.norm(new - theta)) / alpha
            theta = new
            obj, grad, gap, _ = problem.evaluate(theta)
            n_eval += 1
            curve.append((obj, gap, theta.copy()))
            if gap < cfg.epsilon:
                converged, message = True, f"feature gap {gap:.3g} < epsilon"
                break
            if step < cfg.tol:
                converged, message = True, f"projected step {step:.3g} < tol"
                break
            if not math.isfinite(obj):
                message = "objective became non-finite; lower the learning rate"
                break
        return theta, curve, n_eval, converged, message


def objective(
    theta: np.ndarray,
    f_demo: np.ndarray,
    f_samples: np.ndarray,
    mask: np.ndarray | None,
    scales: Sequence[float] | np.ndarray,
    config: SMIRLConfig | None = None,
) -> tuple[float, np.ndarray, float]:
    """The SMIRL objective L(theta), its gradient and the feature gap on raw feature arrays (for checks
    and plots of the landscape)."""
    config = config if config is not None else SMIRLConfig()
    f_demo = np.asarray(f_demo, dtype=np.float64)
    problem, _ = _prepare(f_demo, f_samples, mask, [str(i) for i in range(f_demo.shape[-1])], scales, config)
    obj, grad, gap, _ = problem.evaluate(np.asarray(theta, dtype=np.float64))
    return obj, grad, gap


def make_smirl(overrides: Mapping[str, Any] | None = None) -> SMIRL:
    """The registered factory: SMIRL with ``overrides`` of :class:`SMIRLConfig` fields (typed, validated)."""
    return SMIRL(merge_config(SMIRLConfig(), overrides, "SMIRL"))


register_method("SMIRL", make_smirl)
