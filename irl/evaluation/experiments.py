"""The paper's experiments: train every method on the seen scenario's training split, score it on the
test split and on unseen roundabouts with the same samples, with and without re-distribution, timed.

Methods are registered by name; a method is a factory ``(ExperimentConfig) -> trainer`` whose
``fit(demos, sample_sets, names, redistribution)`` returns ``(reward, history)``. A reward is a
:class:`~irl.model.reward.LinearReward`, or any object with ``rewards(SampleFeatures) -> (r_demo (M,), r_samples (M, K))``
(for reward networks on trajectories).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

from irl.executor import ExecutorConfig
from irl.evaluation.metrics import Evaluation, evaluate, win_counts
from irl.model.reward import LinearReward
from irl.learning.sample_features import RedistributionConfig, SampleFeatures, default_names, sample_features, set_features
from irl.sampler import SamplerConfig, sample_split
from irl.learning.smirl import SMIRL, FitHistory, SMIRLConfig

METHODS: dict[str, Callable[["ExperimentConfig"], Any]] = {}


def register_method(name: str, factory: Callable[["ExperimentConfig"], Any]) -> None:
    METHODS[name] = factory


register_method("SMIRL", lambda cfg: SMIRL(cfg.smirl))


@dataclass(frozen=True)
class ExperimentConfig:
    methods: tuple[str, ...] = ("SMIRL",)
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    smirl: SMIRLConfig = field(default_factory=SMIRLConfig)
    redistribution: RedistributionConfig = RedistributionConfig()
    seed: int = 0
    executor: ExecutorConfig = ExecutorConfig()   # where the sampling runs: local pool (default) or Ray

    def __post_init__(self):
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown method(s) {', '.join(unknown)}; available: {', '.join(METHODS)}")


@dataclass(eq=False)
class StudyResult:
    """Everything one kind (NID or ID) of the study produced."""

    kind: str
    scenario: str
    names: tuple[str, ...]
    counts: dict[str, int]
    rewards: dict[str, Any] = field(default_factory=dict)
    histories: dict[str, FitHistory] = field(default_factory=dict)
    seen: dict[str, Evaluation] = field(default_factory=dict)
    unseen: dict[str, dict[str, Evaluation]] = field(default_factory=dict)
    redistribution: dict[str, Evaluation] = field(default_factory=dict)
    reward_without: Any = None
    times: dict[str, float] = field(default_factory=dict)
    test: SampleFeatures | None = None
    test_demos: list = field(default_factory=list)

    def wins(self, evals: dict[str, Evaluation]) -> dict:
        return win_counts(evals) if len(evals) > 1 else {"wins": {k: None for k in evals}, "ties": 0,
                                                         "n_demonstrations": next(iter(evals.values())).n_demonstrations}

    def to_dict(self) -> dict:
        def ev(e: Evaluation) -> dict:
            return e.to_dict()
        out = {
            "kind": self.kind, "scenario": self.scenario, "features": list(self.names), "counts": self.counts,
            "rewards": {m: (r.to_dict() if isinstance(r, LinearReward) else repr(r)) for m, r in self.rewards.items()},
            "normalized_weights": {m: r.normalized_weights() for m, r in self.rewards.items() if isinstance(r, LinearReward)},
            "fits": {m: h.to_dict() for m, h in self.histories.items()},
            "seen": {m: ev(e) for m, e in self.seen.items()},
            "seen_wins": self.wins(self.seen),
            "unseen": {s: {m: ev(e) for m, e in d.items()} for s, d in self.unseen.items()},
            "unseen_wins": {s: self.wins(d) for s, d in self.unseen.items() if d},
            "redistribution": {k: ev(e) for k, e in self.redistribution.items()},
            "redistribution_wins": self.wins(self.redistribution) if self.redistribution else None,
            "times_seconds": self.times,
        }
        if isinstance(self.reward_without, LinearReward):
            out["reward_without_redistribution"] = self.reward_without.to_dict()
        return out


def score(reward, sf: SampleFeatures, method: str) -> Evaluation:
    """Evaluate a reward on a test set's samples (the same for every method)."""
    if isinstance(reward, LinearReward):
        return evaluate(reward, sf.f_demo, sf.f_samples, sf.mask, sf.xy_demo, sf.xy_samples, method=method)
    r_demo, r_samples = reward.rewards(sf)
    return evaluate(None, sf.f_demo, sf.f_samples, sf.mask, sf.xy_demo, sf.xy_samples, names=sf.names,
                    rewards_demo=r_demo, rewards_samples=r_samples, method=method)


def run_study(kind: str, scenario: str, train: list, test: list, unseen: dict[str, list],
              config: ExperimentConfig = ExperimentConfig(), progress: bool = True,
              log: Callable[[str], None] = print) -> StudyResult:
    """Train on ``train``, score on ``test`` and on each unseen set; also SMIRL without re-distribution."""
    if not train or not test:
        raise ValueError(f"{kind} on {scenario}: need training and test demonstrations, got {len(train)} and {len(test)}")
    names = default_names(train)
    cfg = config
    res = StudyResult(kind, scenario, names, {"train": len(train), "test": len(test),
                                             **{f"unseen:{k}": len(v) for k, v in unseen.items()}})
    sets: dict[str, dict] = {}
    for split, demos in (("train", train), ("test", test), *((f"unseen:{k}", v) for k, v in unseen.items() if v)):
        t0 = time.perf_counter()
        log(f"[{kind}] sampling {split} ({len(demos)} demonstrations)")
        sets[split] = sample_split(demos, cfg.sampler, seed=cfg.seed, progress=progress, executor=cfg.executor)
        res.times[f"sampling_{split}"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    set_features(train, sets["train"], names)   # remembered on the sample sets: the fits below reuse them
    res.test = sample_features(test, sets["test"], names, cfg.redistribution)
    res.test_demos = test
    unseen_sf = {k: sample_features(v, sets[f"unseen:{k}"], names, cfg.redistribution)
                 for k, v in unseen.items() if v}
    res.times["features_and_redistribution"] = time.perf_counter() - t0
    for method in cfg.methods:
        log(f"[{kind}] training {method}")
        t0 = time.perf_counter()
        reward, history = METHODS[method](cfg).fit(train, sets["train"], names, cfg.redistribution)
        res.times[f"training_{method}"] = time.perf_counter() - t0
        res.rewards[method], res.histories[method] = reward, history
        res.seen[method] = score(reward, res.test, method)
        for k, sf in unseen_sf.items():
            res.unseen.setdefault(k, {})[method] = score(reward, sf, method)
    if "SMIRL" in cfg.methods:
        log(f"[{kind}] training SMIRL without re-distribution")
        without = replace(cfg.redistribution, mode="random")
        t0 = time.perf_counter()
        res.reward_without, _ = SMIRL(cfg.smirl).fit(train, sets["train"], names, without)
        res.times["training_SMIRL_without_redistribution"] = time.perf_counter() - t0
        res.redistribution = {"with": res.seen["SMIRL"],
                              "without": score(res.reward_without, res.test, "SMIRL w/o re-distribution")}
    return res
