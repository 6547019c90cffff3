"""The README's headline figures on the real recordings (skipped, with the reason, where ../shared/interaction is
absent): the demonstration counts and splits of the tables, and short SMIRL fits on small real subsets.

The full figures (SR NID MED 0.222 on 33 test demonstrations after 80 training ones; FT ID 0.065 on 83 after
150) take minutes; these subsets take seconds. Their bands were measured on the subsets themselves (SR NID 8 / 6:
MED 0.265, a random sample of the same sets 0.348, log-likelihood per demonstration -3.56 against the uniform
-6.22; FT ID 10 / 6: 0.054, 0.079, -5.81 against -6.22) and leave room for the sampler's last-bit differences
between machines, not for a change of what the method learns."""
import numpy as np

from irl.data.demonstrations import load_demonstrations


def test_ft_id_and_the_other_counts_of_the_tables(sr_scenario, ft_scenario):
    ft_id = load_demonstrations(ft_scenario, ft_scenario.name, "ID")
    assert len(ft_id.demos) == 246
    assert (len(ft_id.split("train")), len(ft_id.split("test"))) == (150, 83)   # and a reserve of 13
    assert sum(d.split not in ("train", "test") for d in ft_id.demos) == 13
    assert len(load_demonstrations(ft_scenario, ft_scenario.name, "NID").demos) == 157
    assert len(load_demonstrations(sr_scenario, sr_scenario.name, "ID").demos) == 23


def short_fit(scenario, kind: str, n_train: int, n_test: int) -> dict:
    """SMIRL (its defaults, paper protocol) on the first ``n_train`` training demonstrations, scored on the first
    ``n_test`` test ones: MED of the argmax, MED of a uniformly random sample of the same sets, log-likelihoods."""
    from irl.evaluation.experiments import score
    from irl.learning.sample_features import sample_features
    from irl.learning.trainer import TrainingData, make_trainer
    from irl.sampler import sample_split
    dset = load_demonstrations(scenario, scenario.name, kind)
    train, test = dset.split("train")[:n_train], dset.split("test")[:n_test]
    sets = sample_split(train + test, progress=False)
    data = TrainingData.of(train, sets)
    reward, _ = make_trainer("SMIRL").fit(data)
    sf = sample_features(test, sets, data.names)
    ev = score(reward, sf, test, "SMIRL")
    random_med = [np.mean(np.sqrt(((np.asarray(sf.xy_samples[i])[sf.mask[i]] - sf.xy_demo[i][None]) ** 2)
                                  .sum((1, 2))) / len(sf.xy_demo[i])) for i in range(len(sf))]
    return {"med": float(ev.med.mean()), "random_med": float(np.mean(random_med)),
            "loglik": float(ev.log_likelihood.mean()), "uniform_loglik": float(-np.log(1 + sf.mask.sum(1)).mean()),
            "theta": dict(zip(reward.names, reward.theta_array))}


def test_sr_nid_short_fit_lands_in_the_headline_band(sr_scenario):
    r = short_fit(sr_scenario, "NID", 8, 6)
    assert 0.12 <= r["med"] <= 0.35, r          # README (80 / 33): 0.222
    assert r["med"] < 0.9 * r["random_med"], r  # the argmax beats a random sample of the same sets
    assert r["loglik"] > r["uniform_loglik"] + 1.0, r
    assert r["theta"]["v_des"] == max(r["theta"].values()), r   # the drivers' speed dominates, as in the full fit


def test_ft_id_short_fit_lands_in_the_headline_band(ft_scenario):
    r = short_fit(ft_scenario, "ID", 10, 6)
    assert 0.02 <= r["med"] <= 0.12, r          # README (150 / 83): 0.065
    assert r["med"] < r["random_med"], r
    assert r["loglik"] > r["uniform_loglik"], r
