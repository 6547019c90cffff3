"""The Laplace-approximated log-likelihood of CIOC (Levine and Koltun 2012; the paper's eq. 13) on banded Hessians.

With R = -sum_k theta_k c_k the reward (c_k = f_k / scale_k, the project's convention), g_k and H_k the
gradient and Hessian of -c_k at the demonstration, g = sum theta_k g_k and H = sum theta_k H_k, the
demonstration's log-likelihood is

    L = 1/2 g^T H^-1 g + 1/2 log|-H| - (d/2) log 2 pi,
    dL/dtheta_k = h^T g_k - 1/2 h^T H_k h + 1/2 tr(H^-1 H_k),   h = H^-1 g.

This module stores A_k = -H_k and b_k = -g_k (the cost's curvature and slope), so that -H = A = sum
theta_k A_k + theta_r R must be positive definite; that is tested by a Cholesky factorisation (never by the
determinant's sign: an indefinite matrix with an even number of negative eigenvalues has a positive one).
R is the Hessian of Levine's regularising feature. Matrices are symmetric in LAPACK's lower band storage,
a[l, j] = A[j + l, j] (a dense matrix is the band of width d).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded
from scipy.linalg.lapack import dpotrs


@dataclass(frozen=True, eq=False)
class Expansion:
    """Second-order expansion of F cost features of one demonstration in d variables."""

    b: np.ndarray       # (F, d) gradients of the costs c_k (= -g_k)
    a: np.ndarray       # (F, w, d) their Hessians (= -H_k), lower band storage of half-width w - 1
    reg: np.ndarray     # (w, d) the regularising feature's Hessian, same storage
    const: float = 0.0  # theta-independent term of the log-likelihood (the log-Jacobian of a change of variables)

    @property
    def dim(self) -> int:
        return self.b.shape[1]


def band_of(dense: np.ndarray, width: int) -> np.ndarray:
    """Lower band storage (..., width, d) of symmetric (..., d, d) matrices."""
    d = dense.shape[-1]
    l, j = np.meshgrid(np.arange(width), np.arange(d), indexing="ij")
    rows = np.minimum(j + l, d - 1)
    return np.where(j + l < d, dense[..., rows, j], 0.0)


def dense_of(band: np.ndarray) -> np.ndarray:
    """The symmetric (..., d, d) matrices of (..., w, d) lower bands."""
    w, d = band.shape[-2:]
    l, j = np.meshgrid(np.arange(w), np.arange(d), indexing="ij")
    inside = j + l < d
    l, j = l[inside], j[inside]
    out = np.zeros(band.shape[:-2] + (d, d))
    out[..., j + l, j] = band[..., l, j]
    out[..., j, j + l] = band[..., l, j]
    return out


def band_matvec(band: np.ndarray, v: np.ndarray) -> np.ndarray:
    """A v for (..., w, d) bands and (..., d) vectors (broadcast)."""
    w, d = band.shape[-2:]
    out = band[..., 0, :] * v
    for l in range(1, w):
        out[..., l:] += band[..., l, : d - l] * v[..., : d - l]
        out[..., : d - l] += band[..., l, : d - l] * v[..., l:]
    return out


def factor(a_band: np.ndarray) -> np.ndarray | None:
    """Cholesky factor (lower band) of a symmetric banded matrix, or None when it is not positive definite."""
    try:
        return cholesky_banded(a_band, lower=True, check_finite=False)
    except (LinAlgError, ValueError):
        return None


def curvature(exp: Expansion, theta: np.ndarray, theta_r: float) -> np.ndarray:
    """-H = sum_k theta_k A_k + theta_r R in band storage."""
    return np.tensordot(theta, exp.a, axes=1) + theta_r * exp.reg


def loglik(exp: Expansion, theta: np.ndarray, theta_r: float = 0.0, gradient: bool = True
           ) -> tuple[float, np.ndarray | None, float | None]:
    """(L, dL/dtheta (F,), dL/dtheta_r); (-inf, None, None) when -H is not positive definite."""
    theta = np.asarray(theta, dtype=np.float64)
    if exp.a.shape[1] == exp.dim:   # a full band: dense LAPACK (blocked) is far faster than the band routines
        return _dense_loglik(exp, theta, theta_r, gradient)
    chol = factor(curvature(exp, theta, theta_r))
    if chol is None:
        return -math.inf, None, None
    b = theta @ exp.b
    h = cho_solve_banded((chol, True), b, check_finite=False)        # h = A^-1 b = H^-1 g
    d, w = exp.dim, exp.a.shape[1]
    value = -0.5 * b @ h + np.log(chol[0]).sum() - 0.5 * d * math.log(2 * math.pi) + exp.const
    if not gradient:
        return float(value), None, None
    inv = band_of(cho_solve_banded((chol, True), np.eye(d), check_finite=False), w)
    inv[1:] *= 2.0                                                   # off-diagonals appear twice in the trace
    quad_k = band_matvec(exp.a, h) @ h                              # h^T A_k h
    trace_k = np.einsum("klj,lj->k", exp.a, inv)
    grad = -exp.b @ h + 0.5 * quad_k + 0.5 * trace_k
    quad_r = float(h @ band_matvec(exp.reg, h))
    grad_r = 0.5 * quad_r + 0.5 * float((exp.reg * inv).sum())
    return float(value), grad, grad_r


def _dense_loglik(exp: Expansion, theta: np.ndarray, theta_r: float, gradient: bool):
    v, g, gr = DenseBatch.of([exp]).loglik(theta, theta_r, gradient)
    if not math.isfinite(v[0]):
        return -math.inf, None, None
    return float(v[0]), (g[0] if gradient else None), (float(gr[0]) if gradient else None)


def selected_inverse(chol: np.ndarray) -> np.ndarray:
    """The band of A^-1 from the lower-band Cholesky factors (M, w, d) of M matrices A = L L^T, in
    O(d w^2) per matrix (Takahashi's recursion, from the last column back): only the band is ever needed
    (tr(A^-1 A_k) with A_k banded), and a dense inverse would cost O(d^2 w)."""
    m, w, d = chol.shape
    z = np.zeros((m, d + w, d + w))                 # dense window, filled only inside the band
    lpad = np.zeros((m, w, d + w))
    lpad[:, :, :d] = chol
    out = np.zeros((m, w, d))
    for j in range(d - 1, -1, -1):
        ljj, col = lpad[:, 0, j], lpad[:, 1:, j]    # (M,), (M, w-1) = L[j+1 .. j+w-1, j]
        zc = -(z[:, j + 1:j + w, j + 1:j + w] @ col[:, :, None])[:, :, 0] / ljj[:, None]
        zjj = 1.0 / ljj ** 2 - (col * zc).sum(axis=1) / ljj
        z[:, j + 1:j + w, j] = zc
        z[:, j, j + 1:j + w] = zc
        z[:, j, j] = zjj
        out[:, 0, j] = zjj
        out[:, 1:, j] = zc
    for l in range(1, w):                           # entries beyond the matrix's own end are not in the band
        out[:, l, d - l:] = 0.0
    return out


@dataclass(frozen=True, eq=False)
class BandedBatch:
    """M banded expansions padded to one (W, D) shape (identity beyond each one's own d): one batched
    evaluation of every likelihood instead of M calls."""

    b: np.ndarray       # (M, F, D)
    a: np.ndarray       # (M, F, W, D)
    reg: np.ndarray     # (M, W, D)
    dims: np.ndarray    # (M,)
    const: np.ndarray   # (M,)

    @classmethod
    def of(cls, exps: list[Expansion]) -> "BandedBatch":
        m, f = len(exps), exps[0].b.shape[0]
        dmax, wmax = max(e.dim for e in exps), max(e.a.shape[1] for e in exps)
        b, a, reg = np.zeros((m, f, dmax)), np.zeros((m, f, wmax, dmax)), np.zeros((m, wmax, dmax))
        for i, e in enumerate(exps):
            w, d = e.a.shape[1:]
            b[i, :, :d], a[i, :, :w, :d], reg[i, :w, :d] = e.b, e.a, e.reg
            reg[i, 0, d:] = 1.0                      # padding: an identity block, theta-independent ...
        return cls(b, a, reg, np.array([e.dim for e in exps]), np.array([e.const for e in exps]))

    def loglik(self, theta: np.ndarray, theta_r: float, gradient: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(L (M,), dL/dtheta (M, F), dL/dtheta_r (M,)); L = -inf where -H is not positive definite."""
        m, _, w, d = self.a.shape
        pad = np.arange(d)[None] >= self.dims[:, None]                       # (M, D)
        curv = np.einsum("f,mfwd->mwd", theta, self.a) + theta_r * self.reg
        curv[:, 0] += pad * (1.0 - theta_r)                                  # ... kept at exactly 1
        chols = [factor(c) for c in curv]
        ok = np.array([c is not None for c in chols])
        value, grad, grad_r = np.full(m, -math.inf), np.zeros((m, self.b.shape[1])), np.zeros(m)
        if not ok.any():
            return value, grad, grad_r
        idx = np.flatnonzero(ok)
        chol = np.stack([chols[i] for i in idx])
        bvec = np.einsum("f,mfd->md", theta, self.b[idx])
        h = np.stack([cho_solve_banded((c, True), v, check_finite=False) for c, v in zip(chol, bvec)])
        logdet_half = np.where(pad[idx], 0.0, np.log(chol[:, 0])).sum(axis=1)
        value[idx] = (-0.5 * (bvec * h).sum(1) + logdet_half - 0.5 * self.dims[idx] * math.log(2 * math.pi)
                      + self.const[idx])
        if not gradient:
            return value, grad, grad_r
        inv = selected_inverse(chol)
        inv[:, 1:] *= 2.0
        quad_k = np.einsum("mfd,md->mf", band_matvec(self.a[idx], h[:, None, :]), h)      # h^T A_k h
        trace_k = np.einsum("mfwd,mwd->mf", self.a[idx], inv)
        grad[idx] = -np.einsum("mfd,md->mf", self.b[idx], h) + 0.5 * quad_k + 0.5 * trace_k
        reg = self.reg[idx].copy()
        reg[:, 0] *= ~pad[idx]                                                 # padding is not regulariser
        quad_r = (band_matvec(reg, h) * h).sum(axis=1)
        grad_r[idx] = 0.5 * quad_r + 0.5 * (reg * inv).sum(axis=(1, 2))
        return value, grad, grad_r


@dataclass(frozen=True, eq=False)
class DenseBatch:
    """M dense expansions (a non-banded feature such as fut_int_dist) padded to one (D, D) shape (identity
    beyond each one's own d): the dense matrices are formed once (not from band storage on every call), the
    likelihoods and gradients are evaluated as (M, ...) array expressions around one LAPACK potrf/potri each."""

    b: np.ndarray       # (M, F, D)
    a: np.ndarray       # (M, F, D, D) dense -H_k
    reg: np.ndarray     # (M, D, D) the regulariser's Hessian (zero in the padding)
    pad: np.ndarray     # (M, D, D) identity on the padding
    dims: np.ndarray    # (M,)
    const: np.ndarray   # (M,)

    @classmethod
    def of(cls, exps: list[Expansion]) -> "DenseBatch":
        m, f, dmax = len(exps), exps[0].b.shape[0], max(e.dim for e in exps)
        b, a = np.zeros((m, f, dmax)), np.zeros((m, f, dmax, dmax))
        reg, pad = np.zeros((m, dmax, dmax)), np.zeros((m, dmax, dmax))
        for i, e in enumerate(exps):
            d = e.dim
            b[i, :, :d], a[i, :, :d, :d], reg[i, :d, :d] = e.b, dense_of(e.a), dense_of(e.reg)
            pad[i, np.arange(d, dmax), np.arange(d, dmax)] = 1.0
        return cls(b, a, reg, pad, np.array([e.dim for e in exps]), np.array([e.const for e in exps]))

    def curvature(self, theta: np.ndarray, theta_r: float) -> np.ndarray:
        return np.einsum("f,mfij->mij", theta, self.a) + theta_r * self.reg + self.pad

    def loglik(self, theta: np.ndarray, theta_r: float, gradient: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(L (M,), dL/dtheta (M, F), dL/dtheta_r (M,)); L = -inf where -H is not positive definite."""
        m, f = self.b.shape[:2]
        chol, inv, ok = _cholesky_inverse(self.curvature(theta, theta_r))
        value, grad, grad_r = np.full(m, -math.inf), np.zeros((m, f)), np.zeros(m)
        if not ok.any():
            return value, grad, grad_r
        idx = slice(None) if ok.all() else np.flatnonzero(ok)   # a slice: no copy of the (M, F, D, D) array
        inv = inv[idx]
        bvec = np.einsum("f,mfd->md", theta, self.b[idx])
        h = np.stack([dpotrs(c, v, lower=1)[0] for c, v in zip(chol[idx], bvec)])   # a solve: more accurate than inv @ b
        logdet_half = np.log(np.diagonal(chol[idx], axis1=1, axis2=2)).sum(axis=1)   # padding contributes log 1
        value[idx] = (-0.5 * (bvec * h).sum(1) + logdet_half - 0.5 * self.dims[idx] * math.log(2 * math.pi)
                      + self.const[idx])
        if not gradient:
            return value, grad, grad_r
        a = self.a[idx]
        grad[idx] = (-np.einsum("mfd,md->mf", self.b[idx], h) + 0.5 * np.einsum("mi,mfij,mj->mf", h, a, h)
                     + 0.5 * np.einsum("mij,mfij->mf", inv, a))
        reg = self.reg[idx]
        grad_r[idx] = 0.5 * np.einsum("mi,mij,mj->m", h, reg, h) + 0.5 * np.einsum("mij,mij->m", inv, reg)
        return value, grad, grad_r


def _cholesky_inverse(mats: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower Cholesky factors and inverses of (M, D, D) symmetric matrices, and (M,) whether each is positive
    definite (a leading pivot <= 0 or NaN: LAPACK potrf's test). Batched over M in numpy with every sum in one
    fixed order (einsum, no BLAS): OpenBLAS's potri gave other last bits at two threads for any size, its potrf
    beyond ~150 variables (MKL's in torch alike), and CIOC's ill-conditioned fit turned them into other tables."""
    m, d = mats.shape[:2]
    chol, ok = np.zeros_like(mats), np.ones(m, dtype=bool)
    for j in range(d):   # Cholesky-Banachiewicz by columns: L[j:, j] from the columns before it
        row = chol[:, j, :j]
        pivot = mats[:, j, j] - np.einsum("mk,mk->m", row, row)
        ok &= pivot > 0
        root = np.sqrt(np.where(ok, pivot, 1.0))
        chol[:, j, j] = root
        chol[:, j + 1:, j] = (mats[:, j + 1:, j] - np.einsum("mik,mk->mi", chol[:, j + 1:, :j], row)) / root[:, None]
    low = np.zeros_like(mats)   # L^-1 (lower), row by row: L X = I
    for i in range(d):
        low[:, i, i] = 1.0 / chol[:, i, i]
        low[:, i, :i] = -np.einsum("mk,mkj->mj", chol[:, i, :i], low[:, :i, :i]) * low[:, i, i, None]
    inv = np.einsum("mki,mkj->mij", low, low)   # A^-1 = X^T X
    chol[~ok], inv[~ok] = 0.0, 0.0
    return chol, inv, ok
