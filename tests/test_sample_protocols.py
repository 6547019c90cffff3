"""Both protocols of a demonstration sampled at once share the paths and suggestions, and every set is the
one its protocol gives alone, bit for bit (also through the cache: ``sample_split(companions=...)``)."""
from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

import irl.sampler.steps as steps
from irl.sampler import SamplerConfig, sample, sample_split
from irl.sampler.steps import sample_protocols
from roundabout_env.kinematics import DT

from test_sampler import crossing_demo, make_agents, make_demo, straight_ref

PROTOCOLS = (SamplerConfig(goal="station"), SamplerConfig(goal="free"))


def assert_same_set(a, b):
    """Every field equal, dtypes and shapes included (a set read from the cache computes its fields lazily)."""
    for name in (f.name for f in fields(a)):
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
        else:
            assert x == y, name


def far_goal_demo(n=120):
    """6 m/s for a second, then 14 m/s: the final station lies beyond the free protocol's reach."""
    speed = np.where(np.arange(n) < 10, 6.0, 14.0)
    demo = make_demo(n=n, v=6.0)
    xy = np.c_[5.0 + np.r_[0.0, np.cumsum(speed[1:] * DT)], np.zeros(n)]
    return replace(demo, xy=xy)


@pytest.fixture
def counted(monkeypatch):
    calls = []
    real = steps.sample_paths
    monkeypatch.setattr(steps, "sample_paths", lambda *a, **k: calls.append(1) or real(*a, **k))
    return calls


@pytest.mark.parametrize("case", ["free road", "parked car", "crossing", "far goal"])
def test_protocols_sampled_together_are_each_protocol_sampled_alone(case, counted):
    n = 100
    demo = {"free road": lambda: make_demo(n=n),
            "parked car": lambda: make_demo(n=n, ref=straight_ref(half=3.5),
                                            agents=make_agents(np.tile([40.0, -2.2], (1, n, 1)), n=n)),
            "crossing": lambda: crossing_demo(n=n)[0],
            "far goal": lambda: far_goal_demo(n=n)}[case]()
    together = sample_protocols(demo, PROTOCOLS, rng=3)
    shared_calls = len(counted)
    alone = [sample(demo, c, rng=3) for c in PROTOCOLS]
    for a, b in zip(together, alone):
        assert_same_set(a, b)
    assert [s.config_hash for s in together] == [c.hash for c in PROTOCOLS]
    # the paths are searched once for both, unless the goal lies beyond the free end's reach
    # (and the free-end set of an unreachable goal, which continues the station set's generator)
    fallback = sum(s.stats.get("goal", "").startswith("free") for s in together)
    if case == "far goal":
        assert shared_calls == len(counted) - shared_calls == 2 + fallback
    else:
        assert shared_calls == 1 + fallback and len(counted) == 3 + 2 * fallback


def test_a_generator_continues_as_after_the_last_protocol_alone():
    demo = make_demo(n=60)
    g1, g2 = np.random.default_rng(5), np.random.default_rng(5)
    sample_protocols(demo, PROTOCOLS, g1)
    sample(demo, PROTOCOLS[-1], g2)
    assert g1.bit_generator.state == g2.bit_generator.state


def test_split_samples_the_companion_protocols_into_the_cache(tmp_path, counted):
    demos = [make_demo(n=60, v=v, key=f"syn/000/{i}") for i, v in enumerate((4.0, 7.0))]
    station, free = PROTOCOLS
    first = sample_split(demos, station, seed=5, workers=1, cache=tmp_path, progress=False, companions=(free,))
    assert len(list(tmp_path.glob("*.npz"))) == 4 and len(counted) == 2   # one path search per demonstration
    again = sample_split(demos, free, seed=5, workers=1, cache=tmp_path, progress=False, companions=(station,))
    assert len(counted) == 2   # read from the cache, nothing sampled
    for cfg, got in ((station, first), (free, again)):
        alone = sample_split(demos, cfg, seed=5, workers=1, cache=False, progress=False)
        for k in alone:
            assert_same_set(got[k], alone[k])


def test_a_failing_companion_leaves_the_requested_set(tmp_path, monkeypatch):
    """A companion protocol that raises does not fail the requested protocol's study: its set is sampled alone
    and nothing is cached for the companion, whose own study then samples it and reports its failure."""
    demos = [make_demo(n=60, v=6.0, key="syn/000/cf")]
    station, free = PROTOCOLS
    real = steps._sample

    def failing(demo, cfg, *a, **k):
        if cfg.goal == "free":
            raise FloatingPointError("free-end protocol failed")
        return real(demo, cfg, *a, **k)

    monkeypatch.setattr(steps, "_sample", failing)
    got = sample_split(demos, station, seed=5, workers=1, cache=tmp_path, progress=False, companions=(free,))
    assert len(list(tmp_path.glob("*.npz"))) == 1
    monkeypatch.setattr(steps, "_sample", real)
    assert_same_set(got["syn/000/cf"], sample_split(demos, station, seed=5, workers=1, cache=False,
                                                    progress=False)["syn/000/cf"])
