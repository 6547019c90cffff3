"""Demonstration sets on the shared data, against FACTS.md."""
from collections import Counter

import numpy as np

from irl.data.demonstrations import extract_id, load_demonstrations
from roundabout_env.features import NID_FEATURES, FeatureContext, feature_array


def test_sr_nid_set(sr_scenario):
    dset = load_demonstrations(sr_scenario, sr_scenario.name, "NID")
    demos = dset.demos
    assert len(demos) == 113
    assert Counter(d.route for d in demos) == {("W", "E"): 110, ("E", "W"): 3}
    assert [sum(d.file_index == i for d in demos) for i in range(10)] == [14, 6, 15, 12, 0, 21, 16, 10, 17, 2]
    assert Counter(d.split for d in demos) == {"train": 80, "test": 33}
    frames = [d.n for d in demos]
    assert min(frames) == 129 and max(frames) == 234
    F = np.stack([feature_array(d.xy, FeatureContext.of(d), NID_FEATURES) for d in demos])
    mean = dict(zip(NID_FEATURES, F.mean(0)))
    # FACTS: f_v 11.5 +- 6.2, f_a_lon 0.21 +- 0.18, f_a_lat 0.61 +- 0.29, f_j_lon 0.17 +- 0.14
    assert abs(mean["v_des"] - 11.5) < 0.2 and abs(mean["a_lon"] - 0.21) < 0.01
    assert abs(mean["a_lat"] - 0.61) < 0.02 and abs(mean["j_lon"] - 0.17) < 0.01


def test_splits_are_seeded_and_stable(sr_scenario):
    a = load_demonstrations(sr_scenario, sr_scenario.name, "NID")
    b = load_demonstrations(sr_scenario, sr_scenario.name, "NID")
    assert [d.key for d in a.split("train")] == [d.key for d in b.split("train")]
    assert not set(d.key for d in a.split("train")) & set(d.key for d in a.split("test"))


def test_ft_id_pairs(ft_scenario):
    demos = extract_id(ft_scenario)
    assert 200 <= len(demos) <= 700
    for d in demos[:50]:
        it = d.interaction
        assert d.duration >= 2.0 - 1e-9
        assert it.other_xy.shape == d.xy.shape
        assert 0 < it.ego_s0 <= 20 and (it.other_s > 0).all() and (it.other_s <= 20).all()
        assert set(d.lanelets) & set(ft_scenario.map.ring)
        assert len(d.agents) and d.agents.xy.shape[1] == d.n
