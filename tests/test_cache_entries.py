"""The stored (uncompressed) entry layout: exact round trips with float32-exact arrays narrowed, checks of
every byte, entries of the earlier deflated layout still read, and the features stored with a sample set."""
import json
import sys
import warnings
import zipfile
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from roundabout_env.cache import CacheWarning, array_digest, load_entry, reduced_precision, save_entry

sys.path.insert(0, str(Path(__file__).parent))
from test_sampler import make_demo  # noqa: E402

rng = np.random.default_rng(5)


def test_float32_exact_arrays_are_stored_narrow_and_read_back_bit_for_bit(tmp_path):
    exact = reduced_precision(rng.normal(0, 5, (40, 30)))
    exact[0, :3] = [-0.0, 0.0, np.inf]
    tiny = exact.copy()
    tiny[1, 1] = 1e-310                                   # a float64 subnormal: not a float32 value
    arrays = {"exact": exact, "full": rng.normal(size=(40, 30)), "tiny": tiny, "i": np.arange(4)}
    p = save_entry(tmp_path / "a.npz", "k", 1, arrays)
    with np.load(p) as z:
        assert z["exact"].dtype == np.float32 and z["full"].dtype == z["tiny"].dtype == np.float64
    back, _ = load_entry(p, "k", 1)
    for k, a in arrays.items():
        assert back[k].dtype == a.dtype and np.array_equal(back[k].view(np.uint8), a.view(np.uint8))
    with zipfile.ZipFile(p) as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}


def test_a_flipped_byte_in_an_array_is_detected(tmp_path):
    x = rng.normal(size=(50, 100))
    p = save_entry(tmp_path / "a.npz", "k", 1, {"x": x})
    raw = bytearray(p.read_bytes())
    at = raw.find(x[25].tobytes()[:16])           # inside the stored array's bytes
    raw[at + 3] ^= 0x10
    p.write_bytes(bytes(raw))
    with pytest.warns(CacheWarning, match="discarding cache entry"):
        assert load_entry(p, "k", 1) is None


def test_an_entry_of_the_earlier_deflated_layout_is_a_miss_with_a_warning(tmp_path):
    """Entries written before the stored layout (byte planes, deflated, version 4) are recomputed, not read."""
    header = {"version": 4, "key": "k", "meta": {"m": 1}, "arrays": {
        "n": {"dtype": "<i8", "shape": [3], "digest": array_digest(np.arange(3))}}}
    p = tmp_path / "old.npz"
    with open(p, "wb") as f:
        np.savez_compressed(f, __header__=np.array(json.dumps(header)), n=np.arange(3))
    with pytest.warns(CacheWarning, match="format version 4, expected 5"):
        assert load_entry(p, "k", 5) is None
    assert not p.exists()

def test_features_are_stored_with_the_set_and_used_only_by_the_same_feature_code(tmp_path, monkeypatch):
    import irl.sampler.sampleset as sampleset
    from irl.learning.sample_features import remember_features, set_features
    from irl.sampler import SamplerConfig, sample_split
    cfg = SamplerConfig().replace(speed={"n_local": 2})
    demos = [make_demo(n=50, v=v, key=f"syn/000/{i}") for i, v in enumerate((4.0, 7.0))]
    names = ("v_des", "a_lon")
    fresh = sample_split(demos, cfg, seed=3, workers=1, cache=tmp_path, progress=False,
                         prepare=partial(remember_features, names=names))
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        cached = sample_split(demos, cfg, seed=3, workers=1, cache=tmp_path, progress=False)
    recomputed = set_features(demos, sample_split(demos, cfg, seed=3, workers=1, cache=False, progress=False), names)
    for d in demos:
        stored = list(cached[d.key].remembered_features().values())
        assert len(stored) == 1 and np.array_equal(stored[0], recomputed[d.key])
        assert np.array_equal(stored[0], list(fresh[d.key].remembered_features().values())[0])
    assert all(np.array_equal(set_features(demos, cached, names)[k], recomputed[k]) for k in recomputed)
    sampleset.feature_code.cache_clear()
    monkeypatch.setattr(sampleset, "feature_code", lambda: "other feature code")
    again = sample_split(demos, cfg, seed=3, workers=1, cache=tmp_path, progress=False)
    assert all(not s.remembered_features() for s in again.values())


# --- lazy reading ------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def stored_set(tmp_path_factory):
    """A fresh set, written to a folder of its own, with features remembered on it."""
    from irl.learning.sample_features import remember_features
    from irl.sampler import SamplerConfig, sample_split
    folder = tmp_path_factory.mktemp("lazy")
    demo = make_demo(n=50, v=6.0, key="syn/000/lazy")
    fresh = sample_split([demo], SamplerConfig().replace(speed={"n_local": 2}), seed=4, workers=1, cache=folder,
                         progress=False, prepare=partial(remember_features, names=("v_des", "a_lon")))[demo.key]
    (path,) = folder.glob("*.npz")
    return fresh, path


def _flip(path: Path, inside: bytes) -> None:
    raw = bytearray(path.read_bytes())
    at = raw.find(inside)
    assert at > 0
    raw[at + 5] ^= 0x20
    path.write_bytes(bytes(raw))


def test_a_lazily_read_set_equals_the_set_it_stores(stored_set, tmp_path):
    import pickle
    from irl.sampler.sampleset import SampleSet
    fresh, path = stored_set
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        lazy = SampleSet.load(path)
    assert "xy" not in lazy.__dict__ and "speed" not in lazy.__dict__   # nothing computed or read beyond the need
    idx = np.array([len(fresh) - 1, 0, len(fresh) // 2])
    assert np.array_equal(lazy.positions(idx), fresh.xy[idx]) and "xy" not in lazy.__dict__
    assert len(lazy) == len(fresh) and lazy.n == fresh.n
    (f_lazy,), (f_fresh,) = lazy.remembered_features().values(), fresh.remembered_features().values()
    assert np.array_equal(f_lazy, f_fresh)
    sub = lazy.subset(idx)
    for name in ("xy", "heading", "speed", "accel", "s", "decision", "path_index"):
        assert np.array_equal(getattr(sub, name), getattr(fresh, name)[idx]), name
    again = pickle.loads(pickle.dumps(SampleSet.load(path)))   # a lazy set travels whole
    for other in (lazy, again):
        for name in ("xy", "heading", "speed", "accel", "s", "decision", "path_index", "suggestion_index",
                     "suggested_s", "suggested_speed", "suggested_xy", "suggested_path", "suggested_decision",
                     "paths_xy", "paths_heading"):
            a, b = getattr(other, name), getattr(fresh, name)
            assert a.dtype == b.dtype and np.array_equal(a, b), name
        assert other.stats == fresh.stats and other.seed == fresh.seed and other.path_step == fresh.path_step
    lazy.save(tmp_path / "again.npz", "k")   # and a lazy set writes the same entry back
    assert np.array_equal(SampleSet.load(tmp_path / "again.npz", "k").positions(), fresh.xy)


def test_a_damaged_member_read_at_opening_makes_the_entry_a_miss(stored_set, tmp_path):
    from irl.sampler.sampleset import SampleSet
    fresh, path = stored_set
    copy = tmp_path / path.name
    copy.write_bytes(path.read_bytes())
    _flip(copy, fresh.s[len(fresh) // 2].tobytes()[:16])   # the arc lengths: every position comes from them
    with pytest.warns(CacheWarning, match="'s' does not match its checksum"):
        assert SampleSet.load(copy) is None
    assert not copy.exists()


def test_a_damaged_deferred_member_is_detected_before_it_is_used(stored_set, tmp_path):
    from roundabout_env.cache import DamagedEntry
    from irl.sampler.sampleset import SampleSet
    fresh, path = stored_set
    copy = tmp_path / path.name
    copy.write_bytes(path.read_bytes())
    _flip(copy, fresh.speed[len(fresh) // 2].astype(np.float32).tobytes()[:16])
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        lazy = SampleSet.load(copy)                 # speeds are read when first used: opening does not see it
        assert np.array_equal(lazy.positions(), fresh.xy) and np.array_equal(lazy.accel, fresh.accel)
    with pytest.warns(CacheWarning, match="discarding cache entry"), pytest.raises(DamagedEntry, match="'speed'"):
        lazy.speed
    assert not copy.exists()                          # the next run samples it again


def test_a_deferred_member_of_an_entry_replaced_since_its_opening_is_not_read_from_the_new_file(stored_set, tmp_path):
    import os
    from roundabout_env.cache import DamagedEntry
    from irl.sampler.sampleset import SampleSet
    fresh, path = stored_set
    copy = tmp_path / path.name
    copy.write_bytes(path.read_bytes())
    lazy = SampleSet.load(copy)
    fresh.subset(np.arange(3)).save(copy)       # another entry under the same name, written atomically
    os.utime(copy, ns=(1, 1))                    # (whatever the clock's resolution)
    with pytest.raises(DamagedEntry, match="replaced after it was opened"):
        lazy.speed
    assert copy.exists() and len(SampleSet.load(copy)) == 3   # the new entry is left alone
