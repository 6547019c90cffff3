"""Proof of the estimator: recover a known reward from demonstrations drawn Boltzmann-rationally.

Each demonstration is drawn from a real sample set with probability proportional to
exp(R*(tau)) = exp(-theta*^T f(tau)/scale); SMIRL is then fitted on those demonstrations
and the same sample sets. Independent of how humans drive, so it tests the estimator alone.
"""
from __future__ import annotations

import numpy as np

from irl.learning.sample_features import SampleFeatures
from irl.learning.smirl import SMIRL, SMIRLConfig
from roundabout_env.features import fit_scales


def recover(sf: SampleFeatures, theta_star: np.ndarray, n_demos: int = 100, seed: int = 0,
            config: SMIRLConfig = SMIRLConfig(l1=0.0)) -> dict:
    """Draw ``n_demos`` demonstrations (cycling over the sample sets), fit, compare with theta*."""
    rng = np.random.default_rng(seed)
    # the demonstrations are drawn from the samples, so the samples are the training set of the scale rule
    scales = fit_scales(sf.f_samples[sf.mask])
    theta_star = np.asarray(theta_star, float)
    sets = np.arange(n_demos) % len(sf)
    f_demo = np.empty((n_demos, len(sf.names)))
    for j, i in enumerate(sets):
        valid = np.flatnonzero(sf.mask[i])
        r = -(sf.f_samples[i, valid] / scales) @ theta_star
        p = np.exp(r - r.max())
        f_demo[j] = sf.f_samples[i, rng.choice(valid, p=p / p.sum())]
    reward, history = SMIRL(config).fit_arrays(f_demo, sf.f_samples[sets], sf.mask[sets], sf.names, scales)
    theta = reward.theta_array
    cos = float(theta @ theta_star / (np.linalg.norm(theta) * np.linalg.norm(theta_star)))
    return {"names": list(sf.names), "theta_star": theta_star.tolist(), "theta": theta.tolist(),
            "cosine": cos, "scale_ratio": float(np.linalg.norm(theta) / np.linalg.norm(theta_star)),
            "iterations": history.iterations, "seconds": history.wall_time, "n_demos": n_demos}
