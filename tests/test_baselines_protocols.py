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
    register_method("count-protocol-fit", lambda overrides=None: _PerProtocol("count-protocol-fit", uses_samples=True))
    names = ("count-free", "count-samples", "count-protocol", "count-protocol-fit")
    for name in names:
        CALLS[name] = []
    dset = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False)
    cfg = ExperimentConfig(methods=names,
                           redistribution=RedistributionConfig(n_samples=50), executor=ExecutorConfig(workers=1))
    return run_protocols("NID", SYNTHETIC_SCENARIO, dset.split("train")[:3], dset.split("test")[:3], {}, cfg,
                         progress=False, log=lambda s: None)


def test_a_sample_free_method_is_fitted_once_and_scored_under_every_protocol(studies):
    first, second = studies
    assert [c[0] for c in CALLS["count-free"]] == ["fit", "predict"]         # once, not once per protocol
    assert second.rewards["count-free"] is first.rewards["count-free"]
    assert second.reused["count-free"] == "station" and first.reused == {}
    assert np.array_equal(second.own_predictions["count-free"]["med"], first.own_predictions["count-free"]["med"])
    # scored on each protocol's own test samples: the log-likelihoods are those of different sample sets
    for study in studies:
        assert study.seen["count-free"].n_demonstrations == 3
        assert np.allclose(study.seen["count-free"].log_likelihood, study.seen["count-samples"].log_likelihood)
    assert not np.allclose(first.test.f_samples, second.test.f_samples, equal_nan=True)
    assert "reused" in time_table(studies) and second.to_dict()["reused_fits"]["count-free"] == "station"


def test_sample_reading_and_protocol_dependent_methods_are_fitted_per_protocol(studies):
    assert [c for c in CALLS["count-samples"] if c[0] == "fit"] == [("fit", None, 3)] * 2
    # set up for each protocol in the order of the config, and never reused
    assert [c for c in CALLS["count-protocol-fit"] if c[0] == "fit"] == [("fit", "station", 3), ("fit", "free", 3)]
    assert "count-protocol-fit" not in studies[1].reused


def test_a_sample_free_fit_is_reused_but_its_own_prediction_follows_the_protocol(studies):
    # CIOC's case: one fit, a prediction to the goal in the paper protocol and a free one in the free-end one
    assert CALLS["count-protocol"] == [("fit", "station", 3), ("predict", "station"), ("predict", "free")]
    assert studies[1].reused == {"count-free": "station", "count-protocol": "station"}
    assert studies[1].rewards["count-protocol"] is studies[0].rewards["count-protocol"]


def test_opt_irl_and_cioc_follow_the_protocol_and_cioc_reads_no_samples():
    from baselines.cioc import make_cioc
    from baselines.opt_irl import make_opt_irl
    from irl.learning.trainer import for_protocol, predicts, uses_samples
    for trainer in (make_opt_irl({"max_iter": 3}), make_cioc({"max_outer": 3})):
        assert for_protocol(trainer, "free").config.forward.goal is False
        assert for_protocol(trainer, "station").config.forward.goal is True
        assert for_protocol(trainer, "free").config == trainer.config.__class__(
            **{**trainer.config.__dict__, "forward": for_protocol(trainer, "free").config.forward})
        assert predicts(trainer)
    assert uses_samples(make_cioc()) is False and uses_samples(make_opt_irl()) is True


def test_a_trainer_with_fit_alone_has_the_defaults():
    from irl.learning.trainer import for_protocol, predicts, uses_samples

    class FitOnly:
        def fit(self, data):
            raise AssertionError("not called")
    trainer = FitOnly()
    assert uses_samples(trainer) and for_protocol(trainer, "free") is trainer and not predicts(trainer)
