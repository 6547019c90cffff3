"""What the sampling workers do beside sampling: they send back where they stored a set, not its arrays, and
they keep freed memory for the next set instead of having the kernel zero it again."""
from __future__ import annotations

import platform
import resource
import shutil

import numpy as np
import pytest

import irl.sampler.split as split
from irl.executor import ExecutorConfig, LocalPool
from irl.sampler import SamplerConfig, sample, sample_split

from test_sample_protocols import PROTOCOLS, assert_same_set
from test_sampler import make_agents, make_demo

CFG = SamplerConfig().replace(speed={"n_local": 3})


def demos():
    parked = make_agents(np.tile([40.0, -2.2], (1, 90, 1)), n=90)
    return [make_demo(n=90, v=6.0, key="syn/000/1"), make_demo(n=90, v=8.0, agents=parked, key="syn/000/2")]


@pytest.mark.parametrize("workers", [1, 2])
def test_new_sets_come_back_from_the_cache_the_workers_wrote_and_outlive_it(tmp_path, workers):
    ds = demos()
    folder = tmp_path / "cache"
    got = sample_split(ds, CFG, seed=5, workers=workers, cache=folder, progress=False,
                       companions=(CFG.replace(goal="free"),))
    assert all(ss._source is not None for ss in got.values())   # read from the entries, not sent whole
    shutil.rmtree(folder)   # e.g. a temporary cache: the sets need none of its files any more
    for d in ds:
        alone = sample(d, CFG, split.demo_seed(5, d.key))
        assert_same_set(got[d.key], split.replace(alone, seed=5))


def test_a_stored_set_that_does_not_load_is_sampled_in_the_driver(tmp_path, monkeypatch):
    ds = demos()
    monkeypatch.setattr(split.SampleSet, "load", classmethod(lambda cls, *a, **k: None))   # every entry a miss
    got = sample_split(ds, CFG, seed=5, workers=1, cache=tmp_path, progress=False)
    for d in ds:
        assert_same_set(got[d.key], split.replace(sample(d, CFG, split.demo_seed(5, d.key)), seed=5))


def _faults_of_a_reused_block(mb: int) -> int:
    """Minor page faults of writing every page of a block of ``mb`` MB, after a block of that size was written
    and freed (Python's buffers: numpy asks for huge pages, which would hide the faults)."""
    size = mb << 20
    touch = bytes(len(range(0, size, 4096)))
    a = bytearray(size)
    a[::4096] = touch
    del a
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    b = bytearray(size)
    b[::4096] = touch
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="the workers tune glibc's allocator only")
def test_a_worker_reuses_freed_memory_without_page_faults():
    # 40 MB: above the largest size glibc serves from its heap by default, so each such block is mapped afresh
    faults = dict(LocalPool(ExecutorConfig(workers=2)).map_batched(_faults_of_a_reused_block, [40, 40]))
    assert max(faults.values()) < 1000   # of 10240 pages: the freed block was handed out again, still resident


def _blas_threads(_) -> list[int]:
    from threadpoolctl import threadpool_info
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_pool_workers_run_one_blas_thread_though_the_driver_loaded_blas_with_more():
    # the BLAS library numpy loaded in this process kept its thread count through the fork: two workers with
    # two BLAS threads each oversubscribe two cores
    from threadpoolctl import threadpool_limits
    with threadpool_limits(2, user_api="blas"):
        threads = dict(LocalPool(ExecutorConfig(workers=2)).map_batched(_blas_threads, [0, 1]))
    assert all(t and max(t) == 1 for t in threads.values()), threads


def test_one_thread_limits_blas_and_torch_within_and_restores_them():
    import torch
    from threadpoolctl import threadpool_info, threadpool_limits

    from irl.executor import one_thread
    with threadpool_limits(2, user_api="blas"):
        torch_threads = torch.get_num_threads()
        with one_thread():
            assert {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] in ("blas", "openmp")} == {1}
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == torch_threads
        assert max(lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas") == 2
