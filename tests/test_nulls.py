"""The null rows: Uniform through the method seam, Random and Closest on a constructed set; resplit seeds."""
from types import SimpleNamespace

import numpy as np
import pytest

from irl.data.demonstrations import load_demonstrations
from irl.evaluation.nulls import CLOSEST, RANDOM, null_evaluations, set_errors, worst_med
from irl.learning.sample_features import RedistributionConfig, SampleFeatures
from irl.learning.trainer import TrainingData, make_trainer
from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root


def _constructed_set():
    """Two demonstrations along x; their samples are the demonstration shifted sideways by known offsets."""
    n = [16, 25]
    offsets = [np.array([0.4, 0.8, 2.0]), np.array([1.0, 3.0])]
    xy_demo = [np.c_[np.linspace(0, 10, k), np.zeros(k)] for k in n]
    xy_samples = [np.stack([xd + [0.0, o] for o in off]) for xd, off in zip(xy_demo, offsets)]
    f_demo = np.array([[1.0, 2.0], [2.0, 4.0]])
    f_samples = np.full((2, 3, 2), np.nan)
    f_samples[0] = [[2.0, 2.0], [1.0, 3.0], [0.5, 2.0]]
    f_samples[1, :2] = [[2.0, 8.0], [4.0, 4.0]]
    mask = np.array([[True, True, True], [True, True, False]])
    sf = SampleFeatures(["a", "b"], ("f1", "f2"), f_demo, f_samples, mask, xy_demo, xy_samples)
    return sf, n, offsets


def test_random_is_the_expectation_and_closest_the_floor():
    sf, n, offsets = _constructed_set()
    nulls = null_evaluations(sf)
    med = [off / np.sqrt(k) for off, k in zip(offsets, n)]   # a constant offset d: MED = d sqrt(N) / N
    random, closest = nulls[RANDOM], nulls[CLOSEST]
    assert np.allclose(random.med, [m.mean() for m in med]) and np.allclose(random.ade, [o.mean() for o in offsets])
    assert np.allclose(closest.med, [m.min() for m in med]) and list(closest.pred_index) == [0, 0]
    assert np.allclose(worst_med(set_errors(sf)), [m.max() for m in med])
    # a constant reward: every member of {demo} + K samples equally likely
    assert np.allclose(random.log_likelihood, -np.log([4, 3]))
    # feature deviation |f_gt - f| / |f_gt|, averaged over each set's samples
    assert np.allclose(random.feature_deviation[0], [(1 + 0 + 0.5) / 3, (0 + 0.5 + 0) / 3])
    assert np.allclose(random.feature_deviation[1], [(0 + 1) / 2, (1 + 0) / 2])
    assert closest.summary()["log_likelihood"] is None and closest.per_demo()["log_likelihood"] == [None, None]


def test_uniform_is_a_method_of_the_seam_with_unit_weights():
    demos = [SimpleNamespace(key="a"), SimpleNamespace(key="b")]
    data = TrainingData(demos, {"a": None, "b": None}, ("f1", "f2"), np.array([2.0, 4.0]), {},
                        RedistributionConfig())
    trainer = make_trainer("Uniform")
    assert trainer.uses_samples is False
    reward, history = trainer.fit(data)
    assert np.allclose(reward.theta, 1.0) and np.allclose(reward.scales, [2.0, 4.0]) and history.converged
    f = np.array([[2.0, 4.0], [4.0, 0.0]])
    assert np.allclose(reward.score(None, None, f), [-2.0, -2.0])   # -(f1 / 2 + f2 / 4)
    assert make_trainer("Uniform", {"weight": 3.0}).fit(data)[0].theta == (3.0, 3.0)
    with pytest.raises(ValueError, match="weight"):
        make_trainer("Uniform", {"weight": -1.0})


def test_a_seed_draws_another_split_of_the_same_demonstrations():
    dset = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False)
    assert dset.resplit(0) is dset   # seed 0: the paper's split, unchanged
    paper = {d.key: (d.split, d.fold) for d in dset.demos}
    other = dset.resplit(1)
    train, test = other.split("train"), other.split("test")
    assert len(train) == len(dset.split("train")) and len(test) == len(dset.split("test"))
    pool = {d.key for d in dset.demos if d.split in ("train", "test")}
    assert {d.key for d in train} | {d.key for d in test} == pool and not {d.key for d in train} & {d.key for d in test}
    assert {d.key for d in test} != {d.key for d in dset.split("test")}
    assert {d.key for d in other.split("val")} <= {d.key for d in train} and other.split("val")
    assert {d.key: (d.split, d.fold) for d in dset.demos} == paper   # the original labels are untouched
    assert [d.key for d in dset.resplit(1).split("test")] == [d.key for d in test]   # seeded
