"""Demonstration sets on the shared data, against FACTS.md."""
from collections import Counter

import numpy as np

from irl.data.demonstrations import SplitSizes, extract_id, load_demonstrations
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
    # the validation split: 20 % of the paper's training split, seeded, disjoint from test and from fit
    val, fit, train = (set(d.key for d in a.split(s)) for s in ("val", "fit", "train"))
    assert len(val) == 16 and val | fit == train and not val & fit
    assert not val & set(d.key for d in a.split("test"))
    assert [d.key for d in a.split("val")] == [d.key for d in b.split("val")]
    c = load_demonstrations(sr_scenario, sr_scenario.name, "NID", sizes=SplitSizes(80, 33, seed=1))
    assert set(d.key for d in c.split("val")) != val


# FACTS.md: ID pairs by merge, keyed by the entry's yield lanelet (id - 30000); N and NE share one merge point
FACTS_PER_MERGE = {(16,): 41, (22,): 18, (41,): 111, (27,): 11, (6, 34, 23, 45): 4, (44,): 67}


def test_ft_id_pairs(ft_scenario):
    demos = extract_id(ft_scenario)
    # both vehicles pass within the merge radius: about 246 (FACTS 252, paper 233); the ego-only rule gave 400+
    assert 230 <= len(demos) <= 260
    entry = {mg.arm: mg.entry_lanelet - 30000 for mg in ft_scenario.map.merges}
    per_merge = Counter(next(k for k in FACTS_PER_MERGE if entry[d.meta["merge"]] in k) for d in demos)
    for lanelets, count in FACTS_PER_MERGE.items():
        assert abs(per_merge[lanelets] - count) <= 4, (lanelets, per_merge[lanelets], count)
    for d in demos[:50]:
        it = d.interaction
        assert d.duration >= 2.0 - 1e-9
        assert it.other_xy.shape == d.xy.shape
        assert 0 < it.ego_s0 <= 20 and (it.other_s > 0).all() and (it.other_s <= 20).all()
        assert set(d.lanelets) & set(ft_scenario.map.ring)
        assert len(d.agents) and d.agents.xy.shape[1] == d.n


def test_a_whole_drive_starts_after_the_ego_backs_up_and_ends_before_it_does_again():
    from irl.data.demonstrations import BACKING_UP, _forward_stretch
    from roundabout_env.tracks import Track
    # east at 1 m/frame for 20 frames, 4 frames back west (0.1 m each: backing up), on east for 30 frames with
    # a 0.05 m jitter back at frame 30 (not backing up), then 5 frames back again
    steps = np.r_[np.full(20, 1.0), np.full(4, -0.1), np.full(6, 1.0), [-0.05], np.full(23, 1.0), np.full(5, -0.1)]
    x = np.r_[0.0, np.cumsum(steps)]
    n = len(x)
    track = Track(1, "car", np.arange(n), np.c_[x, np.zeros(n)], np.zeros((n, 2)), np.zeros(n), 4.5, 1.8)
    assert 0.4 >= BACKING_UP > 0.05
    first, last = _forward_stretch(track, 0, n - 1, window_end=40)
    assert (first, last) == (24, 54)   # after frames 20..23 stepped back; before frame 54 steps back
    assert _forward_stretch(track, 25, 50, window_end=40) == (25, 50)   # no backing up inside: unchanged
