"""Shared fixtures: the real INTERACTION data (skipped when absent) and the synthetic roundabout."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REAL_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "interaction"


@pytest.fixture(scope="session", autouse=True)
def _cache(tmp_path_factory):
    # keep test caches out of the user's cache unless one is set explicitly
    if "SMIRL_CACHE" not in os.environ:
        os.environ["SMIRL_CACHE"] = str(tmp_path_factory.mktemp("smirl-cache"))
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")


@pytest.fixture(scope="session")
def real_root() -> Path:
    if not (REAL_ROOT / "maps").is_dir():
        pytest.skip(f"real INTERACTION data not found at {REAL_ROOT} (tests that need it are skipped)")
    return REAL_ROOT


@pytest.fixture(scope="session")
def sr_scenario(real_root):
    from roundabout_env.scenario import load_scenario
    return load_scenario(real_root, "DR_USA_Roundabout_SR", progress=False)


@pytest.fixture(scope="session")
def ft_scenario(real_root):
    from roundabout_env.scenario import load_scenario
    return load_scenario(real_root, "DR_USA_Roundabout_FT", progress=False)


@pytest.fixture(scope="session")
def synthetic_training():
    """TrainingData of four synthetic NID demonstrations for the trajectory-based baselines (CIOC, Opt-IRL),
    which use no sample sets: those are left empty (None)."""
    from irl.data.demonstrations import load_demonstrations
    from irl.learning.trainer import TrainingData
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    demos = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False).split("train")[:4]
    return TrainingData.of(demos, {d.key: None for d in demos})
