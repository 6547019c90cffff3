"""Opt-IRL: the batched forward optimiser finds known optima; the fit returns finite weights on the seam."""
from dataclasses import dataclass, field

import numpy as np
import pytest

from baselines.forward import ForwardConfig, ForwardProblem
from baselines.opt_irl import OptIRL, OptIRLConfig, make_opt_irl
from roundabout_env.kinematics import DT, Kinematics, kinematics
from roundabout_env.reference import ReferencePath


@dataclass(frozen=True, eq=False)
class StraightDrive:
    """What the forward problem reads of a demonstration, on a straight road at constant speed."""

    speed: float
    n: int = 45
    v_des: float = 10.0
    key: str = "straight"
    interaction: None = None
    reference: ReferencePath = field(default_factory=lambda: ReferencePath(
        np.c_[np.arange(0.0, 300.0, 1.0), np.zeros(300)], np.full(300, 2.0), np.full(300, 2.0)))

    @property
    def xy(self) -> np.ndarray:
        return np.c_[5.0 + self.speed * DT * np.arange(self.n), np.full(self.n, 0.3)]

    @property
    def kin(self) -> Kinematics:
        return kinematics(self.xy)

    @property
    def duration(self) -> float:
        return (self.n - 1) * DT

    @property
    def initial_state(self) -> dict:
        return {"xy": self.xy[0], "heading": 0.0, "speed": self.speed, "a_lon": 0.0}


@pytest.mark.parametrize("v0", [7.0, 12.0])
def test_speed_tracking_cost_gives_constant_speed_at_v_des(v0):
    demos = [StraightDrive(v0), StraightDrive(v0, n=36, key="short")]
    problem = ForwardProblem(demos, ("v_des",), np.ones(1), ForwardConfig(goal=False))
    problem.solve(np.ones(1), 150)
    for xy, d in zip(problem.positions(), demos):
        assert xy.shape == (d.n, 2)
        speed = kinematics(xy).speed
        # from v0 the limits allow 3 m/s^2 up and 5 down: after 1.5 s the speed is v_des, and stays there
        assert np.abs(speed[15:-6] - d.v_des).max() < 0.1    # 1 %: the weave of the first second echoes
        assert np.abs(xy[:, 1] - 0.3).max() < ForwardConfig().max_lateral_offset + 0.05   # a weave adds speed


def test_goal_penalty_brings_the_final_station_to_the_demonstration():
    demo = StraightDrive(6.0)
    goal = ForwardConfig(goal=True, goal_tolerance=0.5, goal_weight=10.0)
    s_end = {}
    for name, cfg in (("free", ForwardConfig(goal=False)), ("goal", goal)):
        problem = ForwardProblem([demo], ("v_des",), np.ones(1), cfg)
        problem.solve(np.ones(1), 300)
        s_end[name] = problem.positions()[0][-1, 0]
    target = demo.xy[-1, 0]
    assert s_end["free"] - target > 10.0              # v_des = 10 m/s drives well past where the driver stopped
    assert abs(s_end["goal"] - target) < abs(s_end["free"] - target) / 3


def test_fit_returns_finite_weights_with_fixed_norm(synthetic_training):
    reward, history = OptIRL(OptIRLConfig(max_iter=3, first_iterations=20, inner_iterations=5)).fit(synthetic_training)
    theta = reward.theta_array
    assert np.isfinite(theta).all() and (theta >= 0).all()
    assert theta.sum() == pytest.approx(len(theta))
    assert history.iterations == 3 and np.isfinite(history.curve("gap")).all()
    assert history.info["n_unevaluated"] == 0
    # three iterations with the gap still closing: stopped by the cap, and marked so
    assert history.hit_cap and not history.converged and history.status == "hit cap"
    pred = OptIRL(OptIRLConfig(forward=ForwardConfig(iterations=10))).predict(reward, synthetic_training.demonstrations[:2])
    assert [p.shape for p in pred] == [d.xy.shape for d in synthetic_training.demonstrations[:2]]
    assert all(np.isfinite(p).all() for p in pred)


def test_fit_stops_when_the_validation_gap_is_flat(synthetic_training):
    # any improvement short of 99 % counts as flat: the first iteration is the best, the second ends the fit
    cfg = OptIRLConfig(max_iter=10, first_iterations=20, inner_iterations=5, patience=1, plateau_tol=0.99)
    reward, history = OptIRL(cfg).fit(synthetic_training)
    assert history.iterations == 2 and history.converged and not history.hit_cap
    assert "flat" in history.message and len(history.curve("val_gap")) == 2
    best = history.info["best_iteration"]
    assert np.allclose(reward.theta_array, history.curve("theta")[best])
    assert history.curve("val_gap")[best] == history.curve("val_gap").min()


def test_factory_reads_nested_overrides():
    trainer = make_opt_irl({"max_iter": 4, "forward": {"goal": False}})
    assert trainer.config.max_iter == 4 and trainer.config.forward.goal is False
    from roundabout_env.configs import ConfigError
    with pytest.raises(ConfigError, match="no_such_option"):   # the one typed merge names the unknown field
        make_opt_irl({"no_such_option": 1})


def test_study_runner_reports_the_own_prediction_of_a_method_that_offers_one():
    import baselines
    from irl.data.demonstrations import load_demonstrations
    from irl.evaluation.experiments import ExperimentConfig, run_study
    from irl.evaluation.tables import all_tables
    from irl.executor import ExecutorConfig
    from irl.learning.sample_features import RedistributionConfig
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    baselines.register()
    dset = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False)
    small = {"max_iter": 2, "first_iterations": 10, "inner_iterations": 3, "forward": {"iterations": 10}}
    cfg = ExperimentConfig(methods=("Opt-IRL",), method_configs={"Opt-IRL": small},
                           redistribution=RedistributionConfig(n_samples=50),
                           executor=ExecutorConfig(workers=1))
    test = dset.split("test")[:2]
    res = run_study("NID", SYNTHETIC_SCENARIO, dset.split("train")[:3], test, {}, cfg, progress=False,
                    log=lambda s: None)
    own = res.own_predictions["Opt-IRL"]
    assert own["med"].shape == (len(test),) and np.isfinite(own["med"]).all() and (own["med"] >= 0).all()
    assert "own prediction" in all_tables([res])
    assert res.to_dict()["own_predictions"]["Opt-IRL"]["med"]["mean"] == pytest.approx(float(own["med"].mean()))
