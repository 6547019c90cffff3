"""The executor choice: the local pool and a local 2-CPU Ray instance give the same samples and tables;
failures are reported by key, finished demonstrations survive a driver crash, a killed worker changes nothing."""
from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from irl.cli import main
from irl.data.demonstrations import load_demonstrations
from irl.executor import ExecutorConfig, Failure, LocalPool, TaskFailures, batches
from irl.sampler import SamplerConfig, sample_split
from irl.sampler.split import cache_path
from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root


@pytest.fixture(scope="module")
def demos():
    return load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False).demos[:6]


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason='Ray is optional: pip install -e ".[ray]" to run these tests')
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def assert_same_sets(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        fa, fb = vars(a[k]), vars(b[k])
        assert fa.keys() == fb.keys()
        for name, va in fa.items():
            if isinstance(va, np.ndarray):
                assert va.dtype == fb[name].dtype and np.array_equal(va, fb[name]), (k, name)
            else:
                assert va == fb[name], (k, name)


def test_batches_cover_every_item_once_and_are_bounded():
    for n, workers, most in ((1, 2, 16), (7, 2, 16), (80, 2, 16), (1000, 8, 16), (9, 100, 3)):
        rs = batches(n, workers, most)
        assert [i for r in rs for i in r] == list(range(n))
        assert max(len(r) for r in rs) <= most
    assert len(batches(80, 2, 16)) == 8   # about four tasks per worker


def test_local_pool_reports_a_raising_item_and_keeps_the_others():
    out = dict(LocalPool(ExecutorConfig(workers=2)).map_batched(math.sqrt, [4.0, -1.0, 9.0]))
    assert out[0] == 2.0 and out[2] == 3.0
    assert isinstance(out[1], Failure) and "ValueError: math domain error" in out[1].error
    assert "Traceback" in out[1].traceback


def test_a_demonstration_that_raises_is_reported_by_key_and_the_rest_is_cached(demos, tmp_path, monkeypatch):
    import irl.sampler.split as split
    bad = demos[2].key
    real = split.sample_protocols

    def sample_protocols(demo, configs, rng):
        if demo.key == bad:
            raise FloatingPointError("no feasible path")
        return real(demo, configs, rng)

    monkeypatch.setattr(split, "sample_protocols", sample_protocols)
    with pytest.raises(TaskFailures, match=f"{bad}: FloatingPointError: no feasible path") as e:
        sample_split(demos, seed=1, workers=1, cache=tmp_path, progress=False)
    assert list(e.value.failures) == [bad]
    cfg = SamplerConfig()
    assert [cache_path(d, cfg, 1, tmp_path).exists() for d in demos] == [d.key != bad for d in demos]


def test_a_driver_crash_keeps_the_finished_demonstrations(demos, tmp_path, monkeypatch):
    import irl.sampler.split as split
    received = []

    class Bar(split.tqdm):   # the driver dies on its 4th result while the pool still has work
        def update(self, n=1):
            if len(received) == 3:
                raise KeyboardInterrupt
            received.append(n)
            return super().update(n)

    monkeypatch.setattr(split, "tqdm", Bar)
    with pytest.raises(KeyboardInterrupt):
        sample_split(demos, seed=2, workers=2, cache=tmp_path, progress=False)
    monkeypatch.undo()
    cfg = SamplerConfig()
    saved = {d.key for d in demos if cache_path(d, cfg, 2, tmp_path).exists()}
    assert len(saved) >= 3   # the workers write each entry as they finish it, before the driver sees it

    calls = []
    real = split.sample_protocols
    monkeypatch.setattr(split, "sample_protocols", lambda d, c, r: calls.append(d.key) or real(d, c, r))
    again = sample_split(demos, seed=2, workers=1, cache=tmp_path, progress=False)
    assert sorted(calls) == sorted({d.key for d in demos} - saved)   # the saved ones are not recomputed
    assert list(again) == [d.key for d in demos]


def test_ray_missing_is_one_line(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)   # import ray now raises ImportError
    assert main(["sample", "--limit", "1", "--quiet", "--ray"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ['smirl: error: Ray is not installed: pip install -e ".[ray]"']


def test_ray_gives_the_same_samples_as_the_local_pool(demos, ray_local):
    local = sample_split(demos, seed=3, workers=2, cache=False, progress=False)
    on_ray = sample_split(demos, seed=3, cache=False, progress=False, executor=ExecutorConfig(ray=True))
    assert_same_sets(local, on_ray)


def test_ray_reports_a_raising_item(ray_local):
    from irl.executor import RayExecutor
    out = dict(RayExecutor(ExecutorConfig(ray=True)).map_batched(math.sqrt, [4.0, -1.0, 9.0]))
    assert out[0] == 2.0 and out[2] == 3.0 and isinstance(out[1], Failure)


def _kill_one_busy_worker(stop: threading.Event, killed: list) -> None:
    """SIGKILL the first Ray worker process seen running a batch (its title is ``ray::run_batch``)."""
    while not stop.is_set() and not killed:
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if cmd.startswith(b"ray::run_batch"):
                os.kill(int(pid), signal.SIGKILL)
                killed.append(int(pid))
                return
        time.sleep(0.02)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds Ray's worker processes through /proc (Linux)")
def test_killing_a_ray_worker_does_not_change_the_result(demos, ray_local):
    local = sample_split(demos, seed=4, workers=2, cache=False, progress=False)
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=_kill_one_busy_worker, args=(stop, killed))
    killer.start()
    try:
        on_ray = sample_split(demos, seed=4, cache=False, progress=False, executor=ExecutorConfig(ray=True))
    finally:
        stop.set()
        killer.join()
    assert killed, "no Ray worker was seen running a batch"
    assert_same_sets(local, on_ray)


def test_sample_command_with_ray_reports_the_same_figures(ray_local, tmp_path):
    def figures(*extra):
        out = tmp_path / f"r{len(extra)}.json"
        assert main(["sample", "--split", "test", "--limit", "3", "--quiet", "--json", str(out), *extra]) == 0
        return {k: v for k, v in json.loads(out.read_text()).items() if k != "throughput"}

    assert figures("--ray") == figures()


def test_a_study_on_ray_gives_the_same_tables(ray_local, tmp_path, monkeypatch):
    """What ``smirl compare --ray`` computes (run_study, then the tables), on a few demonstrations of
    each split so that the test stays short; the full command is compared by hand (see the README)."""
    from irl.evaluation.experiments import ExperimentConfig, run_study
    from irl.evaluation.tables import all_tables
    from roundabout_env.synthetic import UNSEEN_SCENARIO

    nid = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID", progress=False)
    small = load_demonstrations(default_root(), UNSEEN_SCENARIO, "NID", progress=False).demos[:3]
    cfg = ExperimentConfig(methods=("SMIRL",))

    def tables(executor):
        res = run_study("NID", SYNTHETIC_SCENARIO, nid.split("train")[:8], nid.split("test")[:4],
                        {UNSEEN_SCENARIO: small}, replace(cfg, executor=executor), progress=False,
                        log=lambda s: None)
        text = all_tables([res])
        return text[:text.index("**Time**")]   # everything but the wall-clock times

    monkeypatch.setenv("SMIRL_CACHE", str(tmp_path / "local"))
    local = tables(ExecutorConfig(workers=2))
    monkeypatch.setenv("SMIRL_CACHE", str(tmp_path / "ray"))   # nothing cached: Ray samples it all
    on_ray = tables(ExecutorConfig(ray=True))
    assert len(list((tmp_path / "ray" / "samples").iterdir())) == 8 + 4 + 3
    assert on_ray == local and "Table" in local
