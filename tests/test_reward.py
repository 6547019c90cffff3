import json

import numpy as np
import pytest
import torch

from irl.model.reward import FORMAT_VERSION, PAPER_FEATURES, LinearReward, make_metadata
from roundabout_env.errors import DataError

NID = ("a_lon", "j_lon", "a_lat", "v_des")


def _reward(**kw):
    base = dict(names=NID, theta=[2.0, 0.726, 0.002, 0.28], scales=[4.0, 20.0, 3.0, 50.0],
                metadata=make_metadata("smirl", scenario="DR_USA_Roundabout_FT", split="train",
                                       config={"l1": 1e-3, "nested": {"a": 1}}))
    base.update(kw)
    return LinearReward(**base)


def test_call_numpy_matches_formula_and_batches():
    r = _reward()
    f = np.random.default_rng(0).uniform(0, 5, size=(3, 7, 4))
    expected = -(f / np.array(r.scales)) @ np.array(r.theta)
    out = r(f)
    assert out.shape == (3, 7)
    np.testing.assert_allclose(out, expected, rtol=1e-12)
    # more cost, less reward
    assert r(np.array([1.0, 1, 1, 1])) > r(np.array([2.0, 1, 1, 1]))


def test_call_torch_is_differentiable_and_matches_numpy():
    r = _reward()
    f = np.random.default_rng(1).uniform(0, 5, size=(5, 4))
    ft = torch.tensor(f, requires_grad=True)
    out = r(ft)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float64
    np.testing.assert_allclose(out.detach().numpy(), r(f), rtol=1e-12)
    out.sum().backward()
    np.testing.assert_allclose(ft.grad.numpy()[0], -np.array(r.theta) / np.array(r.scales), rtol=1e-12)


def test_call_rejects_wrong_width():
    with pytest.raises(ValueError, match="last axis"):
        _reward()(np.zeros((2, 5)))
    assert _reward()([1.0, 2.0, 3.0, 4.0]) < 0  # plain sequences work too


def test_normalized_weights_a_lon_is_one_else_max():
    w = _reward().normalized_weights()
    assert w["a_lon"] == 1.0
    assert w["j_lon"] == pytest.approx(0.363)
    r = LinearReward(names=("v_des", "a_lat"), theta=[0.5, 2.0], scales=[1, 1])
    assert r.normalized_weights() == {"v_des": 0.25, "a_lat": 1.0}
    z = LinearReward(names=NID, theta=[0, 0, 0, 0], scales=[1, 1, 1, 1])
    assert z.normalized_weights() == {n: 0.0 for n in NID}


def test_validation():
    with pytest.raises(ValueError, match=">= 0"):
        _reward(theta=[1.0, -0.1, 0, 0])
    with pytest.raises(ValueError, match="> 0"):
        _reward(scales=[1.0, 0.0, 1, 1])
    with pytest.raises(ValueError, match="lengths"):
        _reward(theta=[1.0, 1.0])
    with pytest.raises(ValueError, match="duplicate"):
        _reward(names=("a_lon", "a_lon", "a_lat", "v_des"))


def test_round_trip_exact(tmp_path):
    r = _reward(theta=np.array([1 / 3, 0.1, 1e-17, 7.0]), metadata={"method": "smirl", "n": np.int64(3),
                                                                   "arr": np.arange(3)})
    p = r.save(tmp_path / "sub" / "reward.json")
    back = LinearReward.load(p)
    assert back.names == r.names and back.theta == r.theta and back.scales == r.scales
    assert back.metadata == {"method": "smirl", "n": 3, "arr": [0, 1, 2]}
    f = np.random.default_rng(2).uniform(size=(10, 4))
    np.testing.assert_array_equal(back(f), r(f))
    # stable, pretty output: saving twice gives identical bytes, keys sorted
    text = p.read_text()
    r.save(tmp_path / "again.json")
    assert (tmp_path / "again.json").read_text() == text
    data = json.loads(text)
    assert list(data) == sorted(data) and "\n  " in text
    assert data["format_version"] == FORMAT_VERSION


def test_round_trip_six_features(tmp_path):
    r = LinearReward(names=PAPER_FEATURES, theta=[1, .007, .002, .102, .007, .022], scales=[1] * 6,
                     metadata=make_metadata("smirl"))
    assert "created" in r.metadata
    assert LinearReward.load(r.save(tmp_path / "id.json")) == r


def _write(tmp_path, data, name="bad.json"):
    p = tmp_path / name
    p.write_text(json.dumps(data))
    return p


def test_load_errors_name_the_file(tmp_path):
    good = _reward().to_dict()
    with pytest.raises(DataError, match="missing.json.*not found"):
        LinearReward.load(tmp_path / "missing.json")
    p = tmp_path / "garbage.json"
    p.write_text("{not json")
    with pytest.raises(DataError, match="garbage.json.*JSON"):
        LinearReward.load(p)
    with pytest.raises(DataError, match="v2.json.*version 2"):
        LinearReward.load(_write(tmp_path, {**good, "format_version": 2}, "v2.json"))
    no_scales = {k: v for k, v in good.items() if k != "scales"}
    with pytest.raises(DataError, match="noscales.json.*scales"):
        LinearReward.load(_write(tmp_path, no_scales, "noscales.json"))
    with pytest.raises(DataError, match="nover.json.*format_version"):
        LinearReward.load(_write(tmp_path, {k: v for k, v in good.items() if k != "format_version"}, "nover.json"))
    unknown = {**good, "features": ["a_lon", "j_lon", "a_lat", "speed"]}
    with pytest.raises(DataError, match="unknown.json.*speed"):
        LinearReward.load(_write(tmp_path, unknown, "unknown.json"))
    # a caller-supplied vocabulary accepts it; None accepts anything
    assert LinearReward.load(tmp_path / "unknown.json", known_features={"a_lon", "j_lon", "a_lat", "speed"})
    assert LinearReward.load(tmp_path / "unknown.json", known_features=None).names[-1] == "speed"
    with pytest.raises(DataError, match="neg.json.*>= 0"):
        LinearReward.load(_write(tmp_path, {**good, "theta": [1, -1, 0, 0]}, "neg.json"))
    with pytest.raises(DataError, match="list.json.*JSON object"):
        LinearReward.load(_write(tmp_path, [1, 2], "list.json"))
