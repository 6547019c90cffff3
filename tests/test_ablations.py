"""The cross-validation folds of benchmarks/bench_ablations.py: every training demonstration held out once."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_ablations import cv_folds  # noqa: E402


def test_cv_folds_hold_out_every_demonstration_exactly_once_and_are_seeded():
    train = [f"demo{i}" for i in range(23)]
    folds = cv_folds(train, 5, seed=0)
    held = [d for _, h in folds for d in h]
    assert sorted(held) == sorted(train) and len(folds) == 5
    assert all(set(f).isdisjoint(h) and len(f) + len(h) == 23 and 4 <= len(h) <= 5 for f, h in folds)
    assert cv_folds(train, 5, seed=0) == folds and cv_folds(train, 5, seed=1) != folds
    with pytest.raises(SystemExit, match="--cv"):
        cv_folds(train, 1)
