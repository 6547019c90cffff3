"""Fault injection on both caches: corrupt, truncated, empty, shuffled, foreign, concurrent and
interrupted entries are recovered from (discarded with a warning, recomputed), never trusted, never fatal."""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from roundabout_env.cache import (CacheWarning, cache_info, clear_cache, load_entry, save_entry)

sys.path.insert(0, str(Path(__file__).parent))
from test_sampler import make_demo  # noqa: E402


# --- the faults ----------------------------------------------------------------------------------

def truncate(p: Path):
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def empty(p: Path):
    p.write_bytes(b"")


def garbage(p: Path):
    p.write_bytes(os.urandom(2000))


def shuffle_array(p: Path):
    """Rewrite the archive with one array's values permuted (headers and shapes intact)."""
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    name = max((k for k in arrays if k != "__header__"), key=lambda k: arrays[k].size)
    flat = arrays[name].reshape(-1).copy()
    np.random.default_rng(0).shuffle(flat)
    arrays[name] = flat.reshape(arrays[name].shape)
    with open(p, "wb") as f:
        np.savez_compressed(f, **arrays)


def drop_array(p: Path):
    """A zip that lacks one member (e.g. written by another format)."""
    with zipfile.ZipFile(p) as z:
        members = {n: z.read(n) for n in z.namelist()}
    members.pop(sorted(n for n in members if n != "__header__.npy")[0])
    with zipfile.ZipFile(p, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)


def wrong_shape(p: Path):
    """A well-formed entry (right key, version and checksums) whose largest array lost its last row:
    only the caller's validation (shapes, track ids and lengths) can tell."""
    with np.load(p) as z:
        header = json.loads(str(z["__header__"]))
    arrays, meta = load_entry(p, header["key"], header["version"])
    name = max(arrays, key=lambda k: arrays[k].size)
    arrays[name] = arrays[name][:-1]
    save_entry(p, header["key"], header["version"], arrays, meta)


FAULTS = [truncate, empty, garbage, shuffle_array, drop_array]
VALIDATED = FAULTS + [wrong_shape]   # the caches also validate what a well-formed entry holds


# --- the entry format ----------------------------------------------------------------------------

def test_entry_round_trip_is_exact_and_checked(tmp_path):
    rng = np.random.default_rng(1)
    arrays = {"f": rng.normal(size=(7, 33)), "i": np.arange(5), "u": np.array(["free", "yield"]),
              "e": np.zeros((0, 4))}
    p = save_entry(tmp_path / "a.npz", "k1", 3, arrays, {"x": 1})
    back, meta = load_entry(p, "k1", 3)
    assert meta == {"x": 1} and all(np.array_equal(back[k], arrays[k]) for k in arrays)
    assert all(back[k].dtype == arrays[k].dtype for k in arrays)
    with pytest.warns(CacheWarning, match="another key"):
        assert load_entry(p, "k2", 3) is None
    assert not p.exists()   # discarded
    save_entry(p, "k1", 3, arrays)
    with pytest.warns(CacheWarning, match="version 3, expected 4"):
        assert load_entry(p, "k1", 4) is None
    assert load_entry(tmp_path / "absent.npz", "k1", 3) is None   # absent: no warning, just nothing

    def validate(a, meta):
        raise ValueError("track ids differ")
    save_entry(p, "k1", 3, arrays)
    with pytest.warns(CacheWarning, match="track ids differ"):
        assert load_entry(p, "k1", 3, validate) is None


@pytest.mark.parametrize("fault", FAULTS, ids=lambda f: f.__name__)
def test_every_fault_is_detected(tmp_path, fault):
    p = save_entry(tmp_path / "a.npz", "k", 1, {"x": np.linspace(0, 1, 5000).reshape(50, 100), "n": np.arange(50)})
    fault(p)
    with pytest.warns(CacheWarning, match="discarding cache entry"):
        assert load_entry(p, "k", 1) is None


# --- the sample cache ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sample_setup(tmp_path_factory):
    from irl.sampler import SamplerConfig, sample_split
    cfg = SamplerConfig().replace(speed={"n_local": 2})
    demos = [make_demo(n=50, v=v, key=f"syn/000/{i}") for i, v in enumerate((4.0, 7.0))]
    folder = tmp_path_factory.mktemp("samples")
    fresh = sample_split(demos, cfg, seed=3, workers=1, cache=folder, progress=False)
    return demos, cfg, folder, fresh


def _same(a, b):
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in
               ("xy", "speed", "accel", "heading", "decision", "path_index", "suggested_xy", "paths_xy"))


def test_cached_sets_are_identical_to_fresh_ones(sample_setup):
    from irl.sampler import sample_split
    demos, cfg, folder, fresh = sample_setup
    uncached = sample_split(demos, cfg, seed=3, workers=1, cache=False, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        cached = sample_split(demos, cfg, seed=3, workers=1, cache=folder, progress=False)
    assert all(_same(fresh[k], cached[k]) and _same(fresh[k], uncached[k]) for k in fresh)
    assert all(cached[k].key == k and cached[k].stats == fresh[k].stats for k in fresh)


@pytest.mark.parametrize("fault", VALIDATED + ["swapped"], ids=lambda f: getattr(f, "__name__", f))
def test_sample_cache_recovers(sample_setup, fault):
    from irl.sampler import sample_split
    demos, cfg, folder, fresh = sample_setup
    files = sorted(folder.glob("*.npz"))
    assert len(files) == 2
    if fault == "swapped":   # each entry under the other's name
        tmp = files[0].with_name("x")
        files[0].rename(tmp)
        files[1].rename(files[0])
        tmp.rename(files[1])
    else:
        fault(files[0])
    with pytest.warns(CacheWarning, match="discarding cache entry"):
        again = sample_split(demos, cfg, seed=3, workers=1, cache=folder, progress=False)
    assert all(_same(fresh[k], again[k]) for k in fresh)
    with warnings.catch_warnings():   # and the recomputed entries are good again
        warnings.simplefilter("error", CacheWarning)
        sample_split(demos, cfg, seed=3, workers=1, cache=folder, progress=False)


# --- the map-matching cache ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_root(tmp_path_factory):
    """A copy of the synthetic map with a track file of its first 12 tracks (matching takes a moment)."""
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root
    src = default_root()
    root = tmp_path_factory.mktemp("small")
    (root / "maps").mkdir()
    shutil.copy(src / "maps" / f"{SYNTHETIC_SCENARIO}.osm", root / "maps")
    folder = root / "recorded_trackfiles" / SYNTHETIC_SCENARIO
    folder.mkdir(parents=True)
    df = pd.read_csv(src / "recorded_trackfiles" / SYNTHETIC_SCENARIO / "vehicle_tracks_000.csv")
    df[df.track_id.isin(sorted(df.track_id.unique())[:12])].to_csv(folder / "vehicle_tracks_000.csv", index=False)
    return root, SYNTHETIC_SCENARIO


def _lanelets(sc):
    return [(m.track_id, tuple(m.lanelet), m.follows_graph) for f in sc.files for m in f.matches]


def _match_entries():
    from roundabout_env.cache import cache_dir
    return sorted(cache_dir("matches").glob("SMIRL_Synthetic_Roundabout_000_*.npz"))


def test_match_cache_recovers(small_root):
    from roundabout_env.scenario import load_scenario
    root, name = small_root
    clear_cache(("matches",))
    fresh = _lanelets(load_scenario(root, name, progress=False, workers=1, cache=False))
    load_scenario(root, name, progress=False, workers=1)
    for fault in VALIDATED:
        (entry,) = _match_entries()
        fault(entry)
        with pytest.warns(CacheWarning, match="discarding cache entry"):
            assert _lanelets(load_scenario(root, name, progress=False, workers=1)) == fresh
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        assert _lanelets(load_scenario(root, name, progress=False, workers=1)) == fresh


def test_match_cache_is_keyed_on_content(small_root, tmp_path):
    """A same-size edit with the old modification time is a new entry (the old key was path/size/mtime)."""
    from roundabout_env.scenario import load_scenario
    root, name = small_root
    copy = tmp_path / "root"
    shutil.copytree(root, copy)
    csv = copy / "recorded_trackfiles" / name / "vehicle_tracks_000.csv"
    before = load_scenario(copy, name, progress=False, workers=1)
    st = csv.stat()
    df = pd.read_csv(csv)
    first, second = sorted(df.track_id.unique())[:2]
    # swap two tracks' ids: same bytes count, same mtime, other content
    df["track_id"] = df.track_id.replace({first: second, second: first})
    csv.write_text(df.to_csv(index=False))
    assert csv.stat().st_size == st.st_size
    os.utime(csv, ns=(st.st_atime_ns, st.st_mtime_ns))
    n_entries = len(_match_entries())
    after = load_scenario(copy, name, progress=False, workers=1)
    assert len(_match_entries()) == n_entries + 1
    old = {m.track_id: tuple(m.lanelet) for f in before.files for m in f.matches}
    new = {m.track_id: tuple(m.lanelet) for f in after.files for m in f.matches}
    assert new[first] == old[second] and new[second] == old[first]


# --- concurrency and interruption ----------------------------------------------------------------

def _hammer(path: str, seed: int, rounds: int, queue) -> None:
    rng = np.random.default_rng(seed)
    bad = 0
    for _ in range(rounds):
        save_entry(path, "same", 1, {"x": rng.normal(size=(200, 150)), "n": np.arange(200)})
        with warnings.catch_warnings():
            warnings.simplefilter("error", CacheWarning)
            try:
                got = load_entry(path, "same", 1)
                bad += got is None or got[0]["x"].shape != (200, 150)
            except CacheWarning:
                bad += 1
    queue.put(bad)


def test_two_processes_saving_and_reading_the_same_entry(tmp_path):
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    path = str(tmp_path / "entry.npz")
    procs = [ctx.Process(target=_hammer, args=(path, s, 40, q)) for s in (1, 2)]
    for p in procs:
        p.start()
    failures = [q.get(timeout=120) for _ in procs]
    for p in procs:
        p.join()
    assert failures == [0, 0] and all(p.exitcode == 0 for p in procs)
    assert [p.name for p in tmp_path.iterdir()] == ["entry.npz"]   # no temporary files left


def test_a_run_killed_mid_save_leaves_nothing_harmful(tmp_path):
    """The writer dies between writing its temporary file and renaming it (the worst moment)."""
    target = tmp_path / "samples" / "entry.npz"
    code = ("import os, numpy as np\nfrom roundabout_env import cache\n"
            "os.replace = lambda *a: os._exit(9)\n"
            f"cache.save_entry({str(target)!r}, 'k', 1, {{'x': np.ones((100, 100))}})\n")
    env = dict(os.environ, SMIRL_CACHE=str(tmp_path), PYTHONPATH=os.pathsep.join(sys.path))
    assert subprocess.run([sys.executable, "-c", code], env=env).returncode == 9
    assert not target.exists() and len(list(target.parent.iterdir())) == 1   # only the temporary file
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        assert load_entry(target, "k", 1) is None    # absent, recomputed: nothing breaks
    save_entry(target, "k", 1, {"x": np.ones(3)})
    assert load_entry(target, "k", 1) is not None


def test_cache_command_reports_and_clears(tmp_path, monkeypatch, capsys):
    from irl.cli import main
    monkeypatch.setenv("SMIRL_CACHE", str(tmp_path))
    save_entry(tmp_path / "samples" / "a.npz", "a", 1, {"x": np.ones((50, 50))})
    save_entry(tmp_path / "matches" / "b.npz", "b", 1, {"x": np.ones(5)})
    (tmp_path / "samples" / ".c.123.tmp.npz").write_bytes(b"partial")
    info = cache_info()
    assert info["location"] == str(tmp_path)
    assert info["kinds"]["samples"]["entries"] == 1 and info["kinds"]["samples"]["temporary"] == 1
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert str(tmp_path) in out and "samples: 1 entries" in out and "matches: 1 entries" in out
    assert main(["cache", "clear", "--kind", "samples"]) == 0
    assert cache_info()["kinds"]["samples"]["entries"] == 0 and cache_info()["kinds"]["matches"]["entries"] == 1
    assert main(["cache", "clear"]) == 0 and cache_info()["kinds"]["matches"]["entries"] == 0
    with pytest.raises(SystemExit):
        main(["cache", "clear", "--kind", "bogus"])


def test_cache_clear_refuses_unknown_kind():
    with pytest.raises(ValueError, match="unknown cache kind"):
        clear_cache(("bogus",))
