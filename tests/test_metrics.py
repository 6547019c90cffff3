import json

import numpy as np
import pytest
from scipy.special import logsumexp

from irl.evaluation.metrics import evaluate, pad_ragged, win_counts
from irl.model.reward import LinearReward

NID = ("a_lon", "j_lon", "a_lat", "v_des")


def _line(n, offset=(0.0, 0.0), speed=10.0):
    t = np.arange(n) * 0.1
    return np.stack([speed * t, np.zeros(n)], axis=1) + np.asarray(offset)


def _case(rng, m=6, k=5, n=30):
    """Demonstrations with K samples each; sample 2 of every set is an exact copy of the demonstration."""
    f_demo = rng.uniform(0.5, 2.0, size=(m, 4))
    f_samples = f_demo[:, None, :] + rng.uniform(0.2, 1.0, size=(m, k, 4))  # all costlier
    f_samples[:, 2] = f_demo
    xy_demo = [_line(n + i) for i in range(m)]
    xy_samples = [np.stack([_line(n + i, offset=(0.0, 1.0 + j)) if j != 2 else _line(n + i) for j in range(k)])
                  for i in range(m)]
    return f_demo, f_samples, xy_demo, xy_samples


def test_prediction_equal_to_ground_truth_gives_zero_errors():
    reward = LinearReward(names=NID, theta=[1.0, 0.5, 0.1, 0.3], scales=[2, 2, 2, 2], metadata={"method": "smirl"})
    f_demo, f_samples, xy_demo, xy_samples = _case(np.random.default_rng(0))
    ev = evaluate(reward, f_demo, f_samples, None, xy_demo, xy_samples)
    np.testing.assert_array_equal(ev.pred_index, 2)
    np.testing.assert_array_equal(ev.med, 0.0)
    np.testing.assert_array_equal(ev.ade, 0.0)
    np.testing.assert_array_equal(ev.fde, 0.0)
    np.testing.assert_array_equal(ev.feature_deviation, 0.0)
    s = ev.summary()
    assert s["method"] == "smirl" and s["n_demonstrations"] == 6
    assert s["feature_deviation"]["a_lon"] == {"mean": 0.0, "std": 0.0}
    json.dumps(ev.to_dict())  # JSON-ready


def test_constant_offset_med_is_ade_over_sqrt_n():
    n, d = 40, np.array([3.0, 4.0])
    xy_demo = [_line(n), _line(n + 10)]
    xy_samples = [np.stack([_line(n, offset=d), _line(n, offset=(0, 50))]),
                  np.stack([_line(n + 10, offset=(0, 50)), _line(n + 10, offset=d)])]
    ev = evaluate(rewards_demo=np.zeros(2), rewards_samples=np.array([[1.0, 0.0], [0.0, 1.0]]),
                  xy_demo=xy_demo, xy_samples=xy_samples, method="m")
    np.testing.assert_array_equal(ev.pred_index, [0, 1])
    np.testing.assert_allclose(ev.ade, 5.0)
    np.testing.assert_allclose(ev.fde, 5.0)
    np.testing.assert_allclose(ev.med, 5.0 / np.sqrt([n, n + 10]))
    np.testing.assert_allclose(ev.med, ev.ade / np.sqrt([n, n + 10]))
    assert ev.feature_deviation is None and "feature_deviation" not in ev.summary()


def test_ade_fde_on_a_diverging_prediction():
    n = 11
    gt = _line(n)
    pred = gt + np.stack([np.zeros(n), np.arange(n, dtype=float)], axis=1)  # lateral drift 0..10 m
    ev = evaluate(rewards_demo=[0.0], rewards_samples=[[0.0]], xy_demo=[gt], xy_samples=[pred[None]])
    assert ev.ade[0] == pytest.approx(5.0)
    assert ev.fde[0] == pytest.approx(10.0)
    assert ev.med[0] == pytest.approx(np.sqrt((np.arange(n) ** 2).sum()) / n)


def test_dominating_demonstration_has_log_likelihood_near_zero():
    ev = evaluate(rewards_demo=np.array([0.0, 0.0]), rewards_samples=np.full((2, 300), -50.0))
    assert np.all(ev.log_likelihood < 0) and np.all(ev.log_likelihood > -1e-18)
    # and the value is the paper's formula
    r_d, r_s = 0.3, np.array([0.1, -2.0, 1.5])
    ev = evaluate(rewards_demo=[r_d], rewards_samples=[r_s])
    assert ev.log_likelihood[0] == pytest.approx(r_d - logsumexp(np.r_[r_d, r_s]), abs=1e-14)
    assert ev.summary()["log_likelihood"] == pytest.approx(ev.log_likelihood.sum())


def test_extreme_rewards_are_stable():
    ev = evaluate(rewards_demo=[-1e4, 1e4], rewards_samples=[[-1e4 + 1, -2e4], [0.0, 1e4]])
    assert np.all(np.isfinite(ev.log_likelihood))
    assert ev.log_likelihood[1] == pytest.approx(-np.log(2))


def test_linear_reward_and_precomputed_rewards_agree_and_mask_is_honoured():
    rng = np.random.default_rng(1)
    reward = LinearReward(names=NID, theta=[1.0, 0.2, 0.0, 0.5], scales=[1, 3, 1, 2])
    f_demo = rng.uniform(size=(4, 4))
    f_samples = rng.uniform(size=(4, 7, 4))
    mask = np.ones((4, 7), bool)
    mask[:, 5:] = False
    f_samples[:, 5:] = -100.0  # padding that would win if it were used
    a = evaluate(reward, f_demo, f_samples, mask)
    rs = reward(f_samples)
    b = evaluate(rewards_demo=reward(f_demo), rewards_samples=rs[:, :5], method="pre")
    np.testing.assert_array_equal(a.pred_index, b.pred_index)
    np.testing.assert_allclose(a.log_likelihood, b.log_likelihood, rtol=1e-13)
    assert np.all(a.pred_index < 5) and np.all(a.n_samples == 5)
    # ragged lists are the same as the padded array
    c = evaluate(reward, f_demo, [f_samples[i, :5] for i in range(4)])
    np.testing.assert_allclose(c.log_likelihood, a.log_likelihood, rtol=1e-13)
    # a generic callable on features is accepted
    d = evaluate(lambda f: -np.abs(f).sum(axis=-1), f_demo, f_samples, mask, names=NID, method="l1")
    assert d.method == "l1" and d.feature_deviation.shape == (4, 4)


def test_feature_deviation_value_and_guard():
    f_demo = np.array([[2.0, 0.0], [4.0, 1.0]])
    f_samples = np.array([[[3.0, 0.5]], [[2.0, 1.0]]])
    ev = evaluate(rewards_demo=[0.0, 0.0], rewards_samples=[[0.0], [0.0]], f_demo=f_demo, f_samples=f_samples,
                  names=("a_lon", "j_lon"), feature_eps=0.1)
    # a_lon: |2-3|/2, |4-2|/4; j_lon: f_gt = 0 uses eps * mean|f_gt| = 0.1 * 0.5 = 0.05
    np.testing.assert_allclose(ev.feature_deviation[:, 0], [0.5, 0.5])
    np.testing.assert_allclose(ev.feature_deviation[:, 1], [0.5 / 0.05, 0.0])
    fd = ev.summary()["feature_deviation"]
    assert fd["a_lon"] == {"mean": 0.5, "std": 0.0}
    assert fd["j_lon"]["mean"] == pytest.approx(5.0) and fd["j_lon"]["std"] == pytest.approx(5.0)


def test_win_counts_with_ties():
    def ev(ll):
        ll = np.asarray(ll, dtype=float)
        # demo reward 0 and one sample of reward r: ll = -log(1 + e^r), so r = log(e^-ll - 1)
        return evaluate(rewards_demo=np.zeros(len(ll)), rewards_samples=np.log(np.expm1(-ll))[:, None])

    a = ev([-1.0, -2.0, -0.5, -3.0])
    b = ev([-2.0, -1.0, -0.5, -3.0 + 1e-12])
    c = ev([-3.0, -1.5, -0.7, -4.0])
    np.testing.assert_allclose(a.log_likelihood, [-1.0, -2.0, -0.5, -3.0], rtol=1e-12)
    res = win_counts({"smirl": a, "cioc": b, "gcl": c})
    assert res["wins"] == {"smirl": 1, "cioc": 1, "gcl": 0}
    assert res["ties"] == 2 and res["n_demonstrations"] == 4
    assert res["winner"] == ["smirl", "cioc", None, None]
    json.dumps(res)
    # a wider tolerance turns the near tie of b into a tie as well
    assert win_counts({"a": a, "b": b}, tol=1.5)["ties"] == 4


def test_win_counts_requires_same_samples():
    a = evaluate(rewards_demo=[0.0, 0.0], rewards_samples=[[0.0, 1.0], [0.0, 1.0]])
    b = evaluate(rewards_demo=[0.0, 0.0], rewards_samples=[[0.0, 1.0], [0.0]])
    with pytest.raises(ValueError, match="same test set"):
        win_counts({"a": a, "b": b})


def test_pad_ragged():
    arr, mask = pad_ragged([np.ones((2, 3)), np.zeros((4, 3))])
    assert arr.shape == (2, 4, 3) and mask.tolist() == [[True, True, False, False], [True] * 4]
    assert np.isnan(arr[0, 2:]).all()
    with pytest.raises(ValueError, match="trailing shape"):
        pad_ragged([np.ones((2, 3)), np.ones((2, 2))])


def test_errors():
    reward = LinearReward(names=NID, theta=[1, 1, 1, 1], scales=[1, 1, 1, 1])
    f_demo = np.ones((2, 4))
    f_samples = np.ones((2, 3, 4))
    mask = np.ones((2, 3), bool)
    mask[1] = False
    with pytest.raises(ValueError, match=r"\[1\] have no sample"):
        evaluate(reward, f_demo, f_samples, mask)
    with pytest.raises(ValueError, match="not both"):
        evaluate(reward, f_demo, f_samples, rewards_demo=[0, 0], rewards_samples=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="names"):
        evaluate(reward, f_demo, f_samples, names=("a", "b", "c", "d"))
    with pytest.raises(ValueError, match=r"demonstration 0: positions"):
        evaluate(reward, f_demo, f_samples, xy_demo=[np.zeros((5, 2))] * 2,
                 xy_samples=[np.zeros((3, 6, 2))] * 2)
    with pytest.raises(ValueError, match="reward function or precomputed"):
        evaluate(None, f_demo, f_samples)
