"""Every method's fit gives the same weights and scores at one and at two BLAS / torch threads with every thread
pin switched off ($SMIRL_NO_THREAD_PINNING=1): the answer is the problem's, not the arithmetic's last bits.
On interactive demonstrations (the hard kind: standstill, where CIOC's exact Hessians were indefinite): the
synthetic roundabout's always, the real FT ID training pairs where ../shared/interaction is present."""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_limits

from irl.data.demonstrations import load_demonstrations
from irl.evaluation.experiments import score
from irl.learning.sample_features import RedistributionConfig, sample_features
from irl.learning.trainer import TrainingData, make_trainer
from irl.sampler import SamplerConfig, sample_split
from roundabout_env.dataset import InteractionDataset
from roundabout_env.features import FeatureContext, feature_array

METHODS = {
    "SMIRL": None,
    "CIOC": None,
    "Opt-IRL": {"max_iter": 3, "first_iterations": 20, "inner_iterations": 5},
    "GCL": {"total_timesteps": 256, "n_envs": 1, "n_steps": 128, "batch_size": 64, "n_epochs": 1, "bc_steps": 20,
            "dagger_rounds": 1, "cost_steps": 5, "hidden": (16,), "policy_hidden": (16,), "progress": False},
}


def _split(root, scenario: str, n_train: int, n_test: int):
    ds = InteractionDataset(root)
    dset = load_demonstrations(ds, scenario, "ID", progress=False)
    train, test = dset.split("train")[:n_train], dset.split("test")[:n_test]
    sets = sample_split(train + test, SamplerConfig(), seed=0, progress=False)
    rc = RedistributionConfig(n_samples=50)
    data = TrainingData.of(train, sets, redistribution=rc, road_maps={scenario: ds.load_map(scenario)})
    return data, test, sample_features(test, sets, data.names, rc), sets


@pytest.fixture(scope="module", params=["synthetic", "FT"])
def split(request):
    if request.param == "synthetic":
        from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
        return _split(default_root(), SYNTHETIC_SCENARIO, 4, 2)
    return _split(request.getfixturevalue("real_root"), "DR_USA_Roundabout_FT", 6, 3)


@contextmanager
def _threads(threads: int):
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with threadpool_limits(threads):
            yield
    finally:
        torch.set_num_threads(previous)


def _fit(method: str, data: TrainingData, threads: int):
    with _threads(threads):
        return make_trainer(method, METHODS[method]).fit(data)[0]


@pytest.mark.parametrize("method", list(METHODS))
def test_one_and_two_threads_give_the_same_fit(split, method, monkeypatch):
    monkeypatch.setenv("SMIRL_NO_THREAD_PINNING", "1")
    data, test, test_features, _ = split
    one, two = _fit(method, data, 1), _fit(method, data, 2)
    if method == "GCL":   # a network: its parameters
        for (name, a), b in zip(one.net.state_dict().items(), two.net.state_dict().values()):
            np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-6, atol=1e-9, err_msg=name)
    else:
        np.testing.assert_allclose(one.theta_array, two.theta_array, rtol=1e-6)
    a, b = score(one, test_features, test, method), score(two, test_features, test, method)
    # the tables' digits: MED to 3 decimals, the summed log-likelihood to 2
    assert f"{a.med.mean():.3f}" == f"{b.med.mean():.3f}"
    assert f"{a.log_likelihood.sum():.2f}" == f"{b.log_likelihood.sum():.2f}"


def test_the_test_sets_features_are_the_same_bits(split, monkeypatch):
    """The evaluation's inputs (every table's MED, log-likelihood and temperature reads them) computed afresh at
    one and at two threads: the same bits. The Savitzky-Golay products of a short horizon through BLAS gave
    a_lon, j_lon and a_lat other last bits at two threads, which moved the long sums of the tables' last digits."""
    monkeypatch.setenv("SMIRL_NO_THREAD_PINNING", "1")
    data, test, _, sets = split

    def features(threads: int) -> list[np.ndarray]:
        with _threads(threads):
            return [feature_array(sets[d.key].positions(), FeatureContext.of(d), data.names) for d in test]

    for d, one, two in zip(test, features(1), features(2)):
        np.testing.assert_array_equal(one, two, err_msg=d.key)


def test_cioc_dense_likelihood_is_the_same_bits():
    """CIOC's dense Laplace likelihood (the ID kind's: fut_int_dist's Hessian is not banded) and its gradient at
    one and two threads: the same bits. LAPACK's potri gave the inverse other last bits at two threads, which
    moved CIOC's FT ID weights by 2e-5 and its tables' log-likelihood and own-prediction MED."""
    from baselines.laplace import DenseBatch
    rng = np.random.default_rng(0)
    m, f, d = 12, 3, 56   # the median ID horizon: 29 frames, 2 (29 - 2) free coordinates
    roots = rng.normal(size=(m, f, d, d))
    a = roots @ roots.transpose(0, 1, 3, 2) / d
    batch = DenseBatch(rng.normal(size=(m, f, d)), a, np.broadcast_to(np.eye(d), (m, d, d)).copy(),
                       np.zeros((m, d, d)), np.full(m, d), np.zeros(m))

    def likelihood(threads: int):
        with _threads(threads):
            return batch.loglik(np.array([0.5, 1.0, 2.0]), 1e-3)

    for one, two in zip(likelihood(1), likelihood(2)):
        assert np.isfinite(one).all()
        np.testing.assert_array_equal(one, two)


def test_the_switch_turns_every_pin_off(monkeypatch):
    from irl.executor import NO_PINNING_VAR, one_thread, thread_pinning
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        monkeypatch.delenv(NO_PINNING_VAR, raising=False)
        with one_thread():
            assert torch.get_num_threads() == 1
        monkeypatch.setenv(NO_PINNING_VAR, "1")
        assert not thread_pinning()
        with one_thread():
            assert torch.get_num_threads() == 2
        monkeypatch.setenv(NO_PINNING_VAR, "yes")
        with pytest.raises(ValueError, match="SMIRL_NO_THREAD_PINNING must be 0 or 1, got 'yes'"):
            thread_pinning()
    finally:
        torch.set_num_threads(previous)
