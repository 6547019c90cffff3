"""Proof of the estimator: recover a known reward from demonstrations drawn Boltzmann-rationally.

Each demonstration is drawn from a real sample set with probability proportional to
exp(R*(tau)) = exp(-theta*^T f(tau)/scale); SMIRL is then fitted on those demonstrations
and the same sample sets. Independent of how humans drive, so it tests the estimator alone.

:func:`fisher_information` predicts the same test's error without drawing: the maximum-likelihood estimate of
theta from demonstrations drawn this way has covariance ~ F^-1, F the sum over the demonstrations of the
Boltzmann-weighted covariance of their set's normalised features, so a set whose features move together
along some direction (at the same reward) cannot tell that direction's weights apart.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from irl.learning.sample_features import SampleFeatures
from irl.learning.smirl import SMIRL, SMIRLConfig
from roundabout_env.features import fit_scales


def boltzmann(sf: SampleFeatures, theta_star: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scales of the known-reward test and the unnormalised Boltzmann weights (M, K) of every set's samples,
    exp(R* - max R*) with R* = -theta*^T f / scale, 0 where masked."""
    # the demonstrations are drawn from the samples, so the samples are the training set of the scale rule
    scales = fit_scales(sf.f_samples[sf.mask])
    r = np.where(sf.mask, -(np.where(sf.mask[..., None], sf.f_samples, 0.0) / scales) @ theta_star, -np.inf)
    return scales, np.exp(r - r.max(axis=1, keepdims=True))


def fisher_information(sf: SampleFeatures, theta_star: np.ndarray, n_demos: int = 100) -> dict:
    """The Fisher information of theta* (normalised units) for ``n_demos`` demonstrations drawn as :func:`recover`
    draws them, and the angle error of the estimate it predicts.

    "angle_rms": sqrt(trace(P F^-1 P)) / |theta*| with P the projection orthogonal to theta*, the predicted rms
    angle (rad) between theta-hat and theta* (1 - cosine ~ angle^2 / 2); "worst": the unit direction orthogonal to
    theta* of the largest predicted variance and "angle_worst" its standard deviation over |theta*|; infinite
    where F is singular (a direction no set's samples vary along)."""
    theta_star = np.asarray(theta_star, float)
    if theta_star.shape != (len(sf.names),) or not np.linalg.norm(theta_star) > 0:
        raise ValueError(f"theta* must be {len(sf.names)} numbers, not all 0 ({', '.join(sf.names)}), "
                         f"got {theta_star.tolist()}")
    if n_demos < 1:
        raise ValueError(f"n_demos must be at least 1, got {n_demos}")
    scales, weights = boltzmann(sf, theta_star)
    p = weights / weights.sum(axis=1, keepdims=True)                           # (M, K), 0 where masked
    g = np.where(sf.mask[..., None], sf.f_samples, 0.0) / scales               # (M, K, F)
    d = g - np.einsum("mk,mkf->mf", p, g)[:, None]
    cov = np.einsum("mk,mkf,mkg->mfg", p, d, d)                                # (M, F, F) within-set covariance
    counts = np.bincount(np.arange(n_demos) % len(sf), minlength=len(sf))      # demonstrations per set
    info = np.einsum("m,mfg->fg", counts, cov)
    u = theta_star / np.linalg.norm(theta_star)
    proj = np.eye(len(u)) - np.outer(u, u)
    eig = np.linalg.eigvalsh(info)
    if not eig[0] > 1e-12 * max(eig[-1], 1e-300):
        inf = float("inf")
        return {"names": list(sf.names), "information": info, "angle_rms": inf, "angle_worst": inf,
                "worst": np.full(len(u), np.nan), "n_demos": n_demos}
    var = proj @ np.linalg.inv(info) @ proj
    w, v = np.linalg.eigh(var)
    norm = np.linalg.norm(theta_star)
    worst = v[:, -1] * np.sign(v[np.abs(v[:, -1]).argmax(), -1])   # sign fixed: the largest entry positive
    return {"names": list(sf.names), "information": info, "angle_rms": float(np.sqrt(np.trace(var)) / norm),
            "angle_worst": float(np.sqrt(max(w[-1], 0.0)) / norm), "worst": worst, "n_demos": n_demos}


def recover(sf: SampleFeatures, theta_star: np.ndarray, n_demos: int = 100, seed: int = 0,
            config: SMIRLConfig = SMIRLConfig(l1=0.0)) -> dict:
    """Draw ``n_demos`` demonstrations (cycling over the sample sets), fit, compare with theta*."""
    rng = np.random.default_rng(seed)
    theta_star = np.asarray(theta_star, float)
    scales, weights = boltzmann(sf, theta_star)
    sets = np.arange(n_demos) % len(sf)
    f_demo = np.empty((n_demos, len(sf.names)))
    for j, i in enumerate(sets):
        valid = np.flatnonzero(sf.mask[i])
        p = weights[i, valid]
        f_demo[j] = sf.f_samples[i, rng.choice(valid, p=p / p.sum())]
    reward, history = SMIRL(config).fit_arrays(f_demo, sf.f_samples[sets], sf.mask[sets], sf.names, scales)
    theta = reward.theta_array
    cos = float(theta @ theta_star / (np.linalg.norm(theta) * np.linalg.norm(theta_star)))
    return {"names": list(sf.names), "theta_star": theta_star.tolist(), "theta": theta.tolist(),
            "cosine": cos, "scale_ratio": float(np.linalg.norm(theta) / np.linalg.norm(theta_star)),
            "iterations": history.iterations, "seconds": history.wall_time, "n_demos": n_demos}


def draw_demonstrations(demos, sf: SampleFeatures, theta_star: np.ndarray, seed: int = 0) -> tuple[list, np.ndarray]:
    """Every demonstration replaced by one of its own set's samples drawn Boltzmann-rationally under theta*
    (SMIRL's model), as demonstrations any method can train on; and the scales theta* is expressed in."""
    if [d.key for d in demos] != list(sf.keys):
        raise ValueError("draw_demonstrations needs the demonstrations in the order of their sample features")
    rng = np.random.default_rng(seed)
    scales, weights = boltzmann(sf, np.asarray(theta_star, float))
    drawn = []
    for i, d in enumerate(demos):
        valid = np.flatnonzero(sf.mask[i])
        p = weights[i, valid]
        drawn.append(replace(d, xy=np.asarray(sf.xy_samples[i][rng.choice(valid, p=p / p.sum())])))
    return drawn, scales


def cosine_on_scales(theta: np.ndarray, reward_scales: np.ndarray, scales: np.ndarray,
                     theta_star: np.ndarray) -> float:
    """Cosine between theta* and weights learned on other normalisers, once both are on ``scales``
    (R = -theta^T f / reward_scales = -(theta scales / reward_scales)^T f / scales)."""
    w = np.asarray(theta, float) / np.asarray(reward_scales, float) * np.asarray(scales, float)
    t = np.asarray(theta_star, float)
    return float(w @ t / (np.linalg.norm(w) * np.linalg.norm(t) + 1e-300))


def linear_projection(rewards: list[np.ndarray], sf: SampleFeatures, scales: np.ndarray) -> tuple[np.ndarray, float]:
    """The linear cost weights that best explain any reward's scores of the sample sets: least squares of the
    (K,) rewards of each set on its normalised features, both centred within the set (a Boltzmann model sees
    a reward only up to a constant per set), so theta = -slope; and R^2, how much of the within-set spread of
    the scores a linear reward explains."""
    g_rows, r_rows = [], []
    for i, r in enumerate(rewards):
        valid = np.flatnonzero(sf.mask[i])
        g = sf.f_samples[i, valid] / scales
        g_rows.append(g - g.mean(axis=0))
        r_rows.append(np.asarray(r, float)[valid] - np.mean(np.asarray(r, float)[valid]))
    g, r = np.concatenate(g_rows), np.concatenate(r_rows)
    slope = np.linalg.lstsq(g, r, rcond=None)[0]
    resid = r - g @ slope
    return -slope, float(1.0 - resid @ resid / max(r @ r, 1e-300))
