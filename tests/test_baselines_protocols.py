"""The study runner fits a sample-free method once per kind and scores it under every protocol; a
protocol-dependent one is fitted per protocol, set up for it (counting trainers registered here)."""
import numpy as np
import pytest

from irl.data.demonstrations import load_demonstrations
from irl.evaluation.experiments import ExperimentConfig, run_protocols
from irl.evaluation.tables import time_table
from irl.executor import ExecutorConfig
from irl.learning.sample_features import RedistributionConfig
from irl.learning.trainer import FitHistory, register_method
from irl.model.reward import LinearReward
from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root

CALLS: dict[str, list] = {}


class _Counting:
    """Fits a fixed reward and records every fit, prediction and protocol it was set up for."""

    def __init__(self, name: str, uses_samples: bool):
        self.name, self.uses_samples, self.goal = name, uses_samples, None

    def fit(self, data):
        CALLS[self.name].append(("fit", self.goal, len(data.demonstrations)))
        reward = LinearReward(data.names, np.arange(1.0, len(data.names) + 1), data.scales, {"method": self.name})
        return reward, FitHistory({}, 1, 0.0, True)

    def predict(self, reward, demos):
        CALLS[self.name].append(("predict", self.goal))
        return [np.asarray(d.xy) for d in demos]   # the demonstrations themselves: MED 0


class _PerProtocol(_Counting):
    def for_protocol(self, goal):
        out = _PerProtocol(self.name, self.uses_samples)
        out.goal = goal
        return out


@pytest.fixture(scope="module")
def studies():
    register_method("count-free", lambda overrides=None: _Counting("count-free", uses_samples=False))
    register_method("count-samples", lambda overrides=None: _Counting("count-samples", uses_samples=True))
    register_method("count-protocol", lambda overrides=None: _PerProtocol("count-protocol", uses_samples=False))
    for name in ("count-free", "count-samples", "count-protocol"):
        CALLS[name] = []
    dset = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False)
    cfg = ExperimentConfig(methods=("count-free", "count-samples", "count-protocol"),
                           redistribution=RedistributionConfig(n_samples=50), executor=ExecutorConfig(workers=1))
    return run_protocols("NID", SYNTHETIC_SCENARIO, dset.split("train")[:3], dset.split("test")[:3], {}, cfg,
                         progress=False, log=lambda s: None)


def test_a_sample_free_method_is_fitted_once_and_scored_under_every_protocol(studies):
    first, second = studies
    assert [c[0] for c in CALLS["count-free"]] == ["fit", "predict"]         # once, not once per protocol
    assert second.rewards["count-free"] is first.rewards["count-free"]
    assert second.reused == {"count-free": "station"} and first.reused == {}
    assert np.array_equal(second.own_predictions["count-free"]["med"], first.own_predictions["count-free"]["med"])
    # scored on each protocol's own test samples: the log-likelihoods are those of different sample sets
    for study in studies:
        assert study.seen["count-free"].n_demonstrations == 3
        assert np.allclose(study.seen["count-free"].log_likelihood, study.seen["count-samples"].log_likelihood)
    assert not np.allclose(first.test.f_samples, second.test.f_samples, equal_nan=True)
    assert "reused" in time_table(studies) and second.to_dict()["reused_fits"] == {"count-free": "station"}


def test_sample_reading_and_protocol_dependent_methods_are_fitted_per_protocol(studies):
    assert [c for c in CALLS["count-samples"] if c[0] == "fit"] == [("fit", None, 3)] * 2
    # set up for each protocol in the order of the config, and never reused
    assert [c for c in CALLS["count-protocol"] if c[0] == "fit"] == [("fit", "station", 3), ("fit", "free", 3)]
    assert "count-protocol" not in studies[1].reused


def test_opt_irl_follows_the_protocol_and_cioc_reads_no_samples():
    from baselines.cioc import CIOC
    from baselines.opt_irl import make_opt_irl
    trainer = make_opt_irl({"max_iter": 3})
    assert trainer.for_protocol("free").config.forward.goal is False
    assert trainer.for_protocol("station").config.forward.goal is True
    assert trainer.for_protocol("free").config.max_iter == 3
    assert CIOC.uses_samples is False and getattr(trainer, "uses_samples", True) is True
