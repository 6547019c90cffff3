"""The command line starts without the heavy modules only some commands need: listing the methods names the
baselines without importing them (torch, stable-baselines3), numpy features never import torch, and the
Savitzky-Golay operators import scipy.signal only when a series is smoothed."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imported(code: str, modules: tuple[str, ...]) -> dict[str, bool]:
    """Which of ``modules`` a fresh interpreter has imported after running ``code``."""
    probe = f"{code}\nimport sys\nprint(','.join(str(m in sys.modules) for m in {modules!r}))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=ROOT, check=True)
    return dict(zip(modules, (v == "True" for v in out.stdout.strip().splitlines()[-1].split(","))))


def test_the_parser_lists_the_baselines_without_importing_them():
    code = ("from irl.cli import build_parser\nfrom irl.learning.trainer import available_methods\n"
            "build_parser()\nassert {'SMIRL', 'CIOC', 'Opt-IRL', 'GCL'} <= set(available_methods())")
    got = _imported(code, ("torch", "baselines", "stable_baselines3", "scipy.signal"))
    assert got == dict.fromkeys(got, False)


def test_making_a_baseline_loads_its_entry_point():
    got = _imported("from irl.learning.trainer import make_trainer\nmake_trainer('CIOC')", ("baselines.cioc",))
    assert got["baselines.cioc"]


def test_numpy_features_and_rewards_never_import_torch():
    code = ("import numpy as np\nfrom roundabout_env import FeatureContext, feature_array, NID_FEATURES\n"
            "from irl.model.reward import LinearReward\n"
            "xy = np.cumsum(np.full((3, 30, 2), 0.5), axis=1)\n"
            "f = feature_array(xy, FeatureContext(v_des=8.0), NID_FEATURES)\n"
            "LinearReward(NID_FEATURES, np.ones(4), np.ones(4))(f)")
    got = _imported(code, ("torch", "scipy.signal"))
    assert got == {"torch": False, "scipy.signal": True}


def test_torch_positions_still_give_torch_features():
    code = ("import torch\nfrom roundabout_env import FeatureContext, compute_features, NID_FEATURES\n"
            "xy = torch.cumsum(torch.full((3, 30, 2), 0.5, dtype=torch.float64, requires_grad=True), dim=1)\n"
            "f = compute_features(xy, FeatureContext(v_des=8.0), NID_FEATURES)\n"
            "assert isinstance(f, torch.Tensor) and f.requires_grad")
    assert _imported(code, ("torch",))["torch"]
