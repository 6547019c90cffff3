"""CIOC's expansion of a demonstration: g_k and H_k of every feature by torch autograd, in float64, once.

Variables: the demonstration's controls (baselines.controls: the double integrator from its fixed initial
state). Because the dynamics are linear, u = D q + c with q = (p_2 .. p_(N-1)) the free positions and D
the constant second-difference operator / dt^2 (lower triangular, |D| = dt^(-2d)). So

    g_u = D^-T g_q,  H_u = D^-T H_q D^-1,  g_u^T H_u^-1 g_u = g_q^T H_q^-1 g_q,  log|-H_u| = log|-H_q| + 2 d log dt,

and Levine's regulariser -theta_r I on the controls is -theta_r D^T D on q. The likelihood is therefore
computed exactly in q, where the Hessian is banded: each feature's per-step term sees the Savitzky-Golay
window of 11 positions and j_lon one more step, so positions more than SG_WINDOW steps apart never meet
(half-width 2 * SG_WINDOW + 1 in the interleaved x, y order). H_u itself is dense (every control moves
every later position). What was found: a_lon, j_lon, a_lat, v_des and fut_dist are banded; fut_int_dist
is not (the ego's remaining arc length is a cumulative sum of all earlier steps), so ID demonstrations
fall back to the dense Hessian, which their short horizons (median 29 frames) make cheap.

A banded Hessian is recovered from 2 * half-width + 1 Hessian-vector products (Curtis-Powell-Reid
colouring) instead of d; the claimed band is checked against a product with a random vector, and a
mismatch falls back to the dense Hessian, taken by torch.func (forward over reverse, vectorised over the d
directions) and evaluated by laplace.DenseBatch (batched LAPACK over demonstrations).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch

from baselines.laplace import Expansion, band_matvec, band_of
from roundabout_env.kinematics import DT, SG_WINDOW

CostFn = Callable[[torch.Tensor], torch.Tensor]   # (d,) variables -> (F,) normalised cost features
TermsFn = Callable[[torch.Tensor], torch.Tensor]  # (d,) variables -> (N, F) per-step terms (>= 0), mean = costs
HALF_BAND = 2 * SG_WINDOW + 1                      # in variables (x, y interleaved)


def expand(cost: CostFn, q: torch.Tensor, half_band: int | None = HALF_BAND, reg: np.ndarray | None = None,
           const: float = 0.0, check_seed: int = 0) -> tuple[Expansion, bool]:
    """The expansion of ``cost`` at ``q`` and whether the banded Hessian held (else dense)."""
    q = q.detach().to(torch.float64).clone().requires_grad_(True)
    d = q.numel()
    f = cost(q)
    grads = [torch.autograd.grad(f[k], q, create_graph=True, allow_unused=True)[0] for k in range(len(f))]
    grad = torch.stack([torch.zeros_like(q) if g is None else g for g in grads])          # (F, d)

    def hvp(directions: torch.Tensor, features: np.ndarray | None = None) -> np.ndarray:
        """(P, F', d) products H_k v of the features (all, or those indexed) with every direction, in one
        batched backward pass."""
        g = grad if features is None else grad[torch.as_tensor(features)]
        gv = (g @ directions.T).reshape(-1)                                              # (F' * P,)
        if not gv.requires_grad:                                                         # all linear
            return np.zeros((len(directions), len(g), d))
        eye = torch.eye(gv.numel(), dtype=torch.float64)
        out = torch.autograd.grad(gv, q, grad_outputs=eye, is_grads_batched=True, retain_graph=True,
                                  allow_unused=True)[0]
        out = torch.zeros(gv.numel(), d, dtype=torch.float64) if out is None else out
        return out.reshape(len(g), len(directions), d).transpose(0, 1).detach().numpy()

    n_f = len(f)
    dense = np.arange(n_f)                                   # features whose band did not hold: all, at first
    if half_band is not None and 2 * (2 * half_band + 1) < d:
        period = 2 * half_band + 1
        colours = np.arange(d) % period
        y = hvp(torch.as_tensor((colours[None] == np.arange(period)[:, None]).astype(np.float64)))
        l, j = np.meshgrid(np.arange(half_band + 1), np.arange(d), indexing="ij")
        rows = np.minimum(j + l, d - 1)
        # a[k, l, j] = H_k[j + l, j] = y[colour(j), k, j + l]: within the band one column per colour
        a = np.where(j + l < d, np.moveaxis(y[colours[j], :, rows], -1, 0), 0.0)        # (F, w, d)
        v = np.random.default_rng(check_seed).standard_normal(d)
        exact = hvp(torch.as_tensor(v)[None])[0]
        err = np.abs(exact - band_matvec(a, v)).max(axis=1)
        dense = np.flatnonzero(err > 1e-8 * (np.abs(exact).max(axis=1) + 1e-300))       # the band did not hold
    banded = len(dense) == 0
    if not banded:   # a feature is not banded (fut_int_dist): every Hessian in full, forward over reverse
        a = band_of(dense_hessians(cost, q), d)
    w = a.shape[1]
    reg_band = np.zeros((w, d)) if reg is None else _widen(reg, w)
    return Expansion(grad.detach().numpy(), a, reg_band, const), banded


def gauss_newton_expand(terms: TermsFn, q: torch.Tensor, half_band: int | None = HALF_BAND,
                        reg: np.ndarray | None = None, const: float = 0.0) -> tuple[Expansion, bool]:
    """The expansion of the costs c_k = mean_t t_tk (per-step terms t >= 0) with the Gauss-Newton Hessian of
    each term written as a square, t = r^2 with r = sqrt(t): H_k = mean_t 2 grad r grad r^T
    = mean_t grad t grad t^T / (2 t), positive semi-definite for every feature and every demonstration
    (the exact Hessian's second-order part, 2 r hess r, is dropped: at standstill the speed's curvature made
    -H indefinite for any theta). One forward-mode Jacobian of the (N, F) terms; the band is kept where every
    entry beyond it is zero, else the matrices are dense. Returns the expansion and whether it is banded."""
    q = q.detach().to(torch.float64)
    t = terms(q).detach().numpy()                                               # (N, F)
    jac = torch.func.jacfwd(terms)(q).numpy()                                   # (N, F, d)
    n, d = t.shape[0], q.numel()
    weight = np.where(t > 1e-300, 1.0 / np.sqrt(2.0 * np.maximum(t, 1e-300)), 0.0)
    w_jac = jac * weight[..., None]                                             # grad r (up to sqrt 2)
    grad = jac.mean(axis=0)                                                     # (F, d)
    hess = np.einsum("tfi,tfj->fij", w_jac, w_jac) / n                         # (F, d, d)
    banded = half_band is not None and 2 * (2 * half_band + 1) < d
    if banded:
        off = np.abs(np.subtract.outer(np.arange(d), np.arange(d))) > half_band
        banded = not np.abs(hess[:, off]).max(initial=0.0) > 0.0
    a = band_of(hess, half_band + 1 if banded else d)
    w = a.shape[1]
    reg_band = np.zeros((w, d)) if reg is None else _widen(reg, w)
    return Expansion(grad, a, reg_band, const), banded


def dense_hessians(cost: CostFn, q: torch.Tensor) -> np.ndarray:
    """(F, d, d) Hessians of every feature: d forward-mode products of the reverse-mode gradient, vectorised
    by torch.func (5-6x faster than d batched reverse-over-reverse products on the ID features)."""
    full = torch.func.jacfwd(torch.func.jacrev(cost))(q.detach()).numpy()
    return 0.5 * (full + full.transpose(0, 2, 1))                                     # symmetrise round-off


def _widen(band: np.ndarray, width: int) -> np.ndarray:
    out = np.zeros((width, band.shape[1]))
    out[: min(width, len(band))] = band[:width]
    return out


def control_regulariser(n: int) -> np.ndarray:
    """D^T D in q (lower band, half-width 4): Levine's regulariser, -I on every control, seen from q."""
    m = n - 2
    d1 = np.zeros((m, m))
    idx = np.arange(m)
    d1[idx, idx] = 1.0
    d1[idx[1:], idx[:-1]] = -2.0
    d1[idx[2:], idx[:-2]] = 1.0
    dtd = d1.T @ d1 / DT ** 4
    full = np.kron(dtd, np.eye(2))                                     # x and y interleaved
    return band_of(full, 5)


def control_log_jacobian(d: int) -> float:
    """L_u - L_q = -log|D| = 2 d log dt: the constant that makes the likelihood one of the controls."""
    return 2.0 * d * math.log(DT)
