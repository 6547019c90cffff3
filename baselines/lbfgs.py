"""L-BFGS with a backtracking line search that treats an infinite objective as "step too long".

CIOC's objective is +inf wherever some -H is not positive definite (Levine's code returns a log-det of
-inf there and lets its line search back off); scipy's L-BFGS-B interpolates through such values and
may stop abnormally, so the few parameters of CIOC are optimised by this small, deterministic variant.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class LBFGSResult:
    x: np.ndarray
    fun: float
    iterations: int
    evaluations: int
    converged: bool
    message: str


def minimize_lbfgs(fun: Callable[[np.ndarray], tuple[float, np.ndarray]], x0: np.ndarray, max_iter: int = 200,
                   gtol: float = 1e-6, ftol: float = 1e-10, memory: int = 10, max_backtracks: int = 40
                   ) -> LBFGSResult:
    """Minimise ``fun(x) -> (value, gradient)`` from a point where it is finite."""
    x = np.asarray(x0, dtype=np.float64).copy()
    f, g = fun(x)
    evals = 1
    if not np.isfinite(f):
        raise ValueError(f"L-BFGS needs a finite starting point; the objective is {f} at {x}")
    s_hist: list[np.ndarray] = []
    y_hist: list[np.ndarray] = []
    for it in range(1, max_iter + 1):
        if np.max(np.abs(g)) < gtol:
            return LBFGSResult(x, f, it - 1, evals, True, "gradient below tolerance")
        d = -_two_loop(g, s_hist, y_hist)
        if g @ d >= 0:          # not a descent direction (curvature pairs went stale): restart
            s_hist.clear()
            y_hist.clear()
            d = -g
        step = 1.0 if s_hist else min(1.0, 1.0 / max(np.linalg.norm(g), 1e-12))
        for _ in range(max_backtracks):
            x_new = x + step * d
            f_new, g_new = fun(x_new)
            evals += 1
            if np.isfinite(f_new) and f_new <= f + 1e-4 * step * (g @ d):
                break
            step *= 0.5
        else:
            return LBFGSResult(x, f, it, evals, False, "line search failed")
        s, y = x_new - x, g_new - g
        if s @ y > 1e-12 * (y @ y):
            s_hist.append(s)
            y_hist.append(y)
            if len(s_hist) > memory:
                s_hist.pop(0)
                y_hist.pop(0)
        done = abs(f - f_new) <= ftol * max(1.0, abs(f), abs(f_new))
        x, f, g = x_new, f_new, g_new
        if done:
            return LBFGSResult(x, f, it, evals, True, "relative reduction below tolerance")
    return LBFGSResult(x, f, max_iter, evals, False, "iteration limit")


def _two_loop(g: np.ndarray, s_hist: list[np.ndarray], y_hist: list[np.ndarray]) -> np.ndarray:
    q = g.copy()
    alphas = []
    for s, y in zip(reversed(s_hist), reversed(y_hist)):
        a = (s @ q) / (y @ s)
        alphas.append(a)
        q -= a * y
    if s_hist:
        q *= (s_hist[-1] @ y_hist[-1]) / (y_hist[-1] @ y_hist[-1])
    for (s, y), a in zip(zip(s_hist, y_hist), reversed(alphas)):
        q += (a - (y @ q) / (y @ s)) * s
    return q


def polish_newton(fun: Callable[[np.ndarray], tuple[float, np.ndarray]], x: np.ndarray, steps: int = 3,
                  h: float = 1e-5) -> tuple[np.ndarray, float, int]:
    """Newton steps from ``x`` with the Hessian from central differences of the gradient, each kept only if
    it shrinks the gradient: after L-BFGS has stopped on a small relative reduction, the iterate can
    still lie 1e-5 (relative) off the optimum along a flat direction, which is where the thread count's last
    bits moved CIOC's weights; Newton's steps end where the gradient vanishes to round-off. Returns the
    point, its value and the evaluations spent."""
    x = np.asarray(x, dtype=np.float64).copy()
    f, g = fun(x)
    evals = 1
    for _ in range(steps):
        cols = []
        for e in np.eye(len(x)) * h:
            cols.append((fun(x + e)[1] - fun(x - e)[1]) / (2 * h))
            evals += 2
        hess = 0.5 * (np.array(cols) + np.array(cols).T)
        try:
            step = -np.linalg.solve(hess, g)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(step)) or g @ step >= 0:   # not a descent direction: not near a minimum
            break
        f_new, g_new = fun(x + step)
        evals += 1
        # judged by the gradient: this close to the optimum the objective changes by less than its round-off
        if not (np.isfinite(f_new) and np.linalg.norm(g_new) < np.linalg.norm(g)):
            break
        x, f, g = x + step, f_new, g_new
    return x, f, evals
