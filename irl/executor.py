"""Where the parallel per-demonstration work runs: a local process pool (the default) or a Ray cluster.

Both executors run the same function on the same items, in batches (a task carries seconds of work,
not milliseconds), and yield ``(index, result)`` as each batch arrives, so the caller can save every
finished item at once: a crash of the driver then loses at most the batches still running. An item
that raises does not stop the others; it comes back as a :class:`Failure` carrying its traceback, and
:func:`raise_failures` reports all of them by key once the run is over.

Ray is optional (``pip install -e ".[ray]"``): ``ExecutorConfig(ray=True)``, or the environment variable
``SMIRL_RAY_ADDRESS`` (``auto``, ``ray://host:port``, ``host:port``), selects it. Without an address,
``ray.init`` starts a local instance. Results travel back through Ray's object store, so no node needs
to share a filesystem with the driver; the driver writes the cache.
"""
from __future__ import annotations

import copy
import ctypes
import math
import os
import signal
import sys
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from threadpoolctl import threadpool_limits

RAY_ADDRESS_VAR = "SMIRL_RAY_ADDRESS"
# "1": no thread pinning at all (neither the workers' nor one_thread's), so that a test or a user can check that
# the results do not depend on the thread count; the pinning is a speed and bit-exactness convenience only
NO_PINNING_VAR = "SMIRL_NO_THREAD_PINNING"
INSTALL_RAY = 'Ray is not installed: pip install -e ".[ray]"'
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")
# glibc's mallopt parameters (malloc.h), and the sizes the workers use (see retain_freed_memory)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_WORKER_MMAP_THRESHOLD, _WORKER_TRIM_THRESHOLD = 256 << 20, 512 << 20


@dataclass(frozen=True)
class ExecutorConfig:
    """ray: use Ray even without an address (a local instance). address: a Ray cluster (implies ray);
    None reads $SMIRL_RAY_ADDRESS. workers: local processes, or the CPUs of a local Ray instance
    (default: the CPU count). max_batch: items per task at most (the unit of loss in a crash).
    max_retries: Ray's retries of a task whose worker died."""

    ray: bool = False
    address: str | None = None
    workers: int | None = None
    max_batch: int = 16
    max_retries: int = 3

    def __post_init__(self):
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {self.workers}")
        if self.max_batch < 1 or self.max_retries < 0:
            raise ValueError(f"max_batch must be ≥ 1 and max_retries ≥ 0, got {self.max_batch}, {self.max_retries}")

    def resolved_address(self) -> str | None:
        return self.address or os.environ.get(RAY_ADDRESS_VAR) or None

    @property
    def uses_ray(self) -> bool:
        return self.ray or self.resolved_address() is not None


@dataclass(frozen=True)
class Failure:
    """An item whose function raised: the exception's one-line summary and the worker's traceback."""

    error: str
    traceback: str


class TaskFailures(RuntimeError):
    """Some items raised; ``failures`` maps each item's key to its :class:`Failure`."""

    def __init__(self, what: str, failures: dict[str, Failure]):
        self.failures = failures
        listed = "; ".join(f"{k}: {f.error}" for k, f in list(failures.items())[:5])
        more = f" (and {len(failures) - 5} more)" if len(failures) > 5 else ""
        super().__init__(f"{what} failed for {len(failures)} item(s): {listed}{more}")


def raise_failures(what: str, failures: dict[str, Failure]) -> None:
    if failures:
        raise TaskFailures(what, failures)


def thread_pinning() -> bool:
    """Whether the workers and :func:`one_thread` pin one thread (unless ``$SMIRL_NO_THREAD_PINNING`` is 1)."""
    value = os.environ.get(NO_PINNING_VAR, "").strip()
    if value not in ("", "0", "1"):
        raise ValueError(f"${NO_PINNING_VAR} must be 0 or 1, got {value!r}")
    return value != "1"


def single_threaded() -> None:
    """Worker setup: one BLAS / torch thread (the workers are the parallelism; more threads per process
    only oversubscribe the cores), and SIGINT left to the driver, which stops the workers itself."""
    if thread_pinning():
        for v in _THREAD_VARS:   # for libraries loaded from here on ...
            os.environ[v] = "1"
        # ... and the BLAS numpy already loaded before the fork, which read its thread count then: two workers
        # with two spinning BLAS threads each on two cores took the NID study from 18.7 to 22-25 s
        threadpool_limits(1)
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    retain_freed_memory()


@contextmanager
def one_thread():
    """One BLAS, OpenMP and torch thread within (restored after): what the learners and the studies run under.
    Their arrays are small, so more threads only contend. It is a speed and bit-exactness convenience, not what
    makes the answer: a sum split over threads adds in another order, and every fit gives the same tables to
    their digits with the pins off at one or two threads (tests/test_thread_count.py). It once was: CIOC's fit
    on 30 FT ID pairs ended at fut_dist 0.65 with one BLAS thread and 7.2 with two, until its Laplace problem
    was made well posed (docs/baseline-fits.md). ``$SMIRL_NO_THREAD_PINNING=1`` makes it do nothing."""
    # torch imported inside the block would keep its own thread count (threadpoolctl limits only the libraries
    # loaded on entry), so callers import what they need first (run_study imports the methods)
    if not thread_pinning():
        yield
        return
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch else None
    if torch:
        torch.set_num_threads(1)
    try:
        with threadpool_limits(1):
            yield
    finally:
        if torch:
            torch.set_num_threads(threads)


def retain_freed_memory() -> bool:
    """Let glibc's malloc keep freed memory for the next allocation (True if it could be told): a sampling
    worker allocates and frees (K, N) float64 arrays of several MB many times a set. By default glibc maps
    large allocations afresh (above a threshold that starts at 128 kB and follows what is freed, up to 32 MB)
    and returns freed memory at the top of its heap to the kernel, which then zeroes every page again on its
    first touch: a tenth of a worker's CPU time and a sixth of sampling's went to that (system time, page
    faults). For the short-lived pool workers only: their peak memory did not grow by it."""
    try:
        mallopt = ctypes.CDLL(None).mallopt   # the C library this process runs on
    except (OSError, AttributeError, TypeError):   # no mallopt (macOS, Windows): its allocator as it is
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _WORKER_MMAP_THRESHOLD)) & bool(mallopt(_M_TRIM_THRESHOLD,
                                                                                 _WORKER_TRIM_THRESHOLD))


def run_batch(fn: Callable, items: Sequence) -> list:
    """``fn`` on each item; an item that raises becomes a :class:`Failure` instead of losing the batch."""
    out = []
    for item in items:
        try:
            out.append(fn(item))
        except Exception as e:  # reported by key to the caller; the batch goes on
            out.append(Failure(f"{type(e).__name__}: {e}", traceback.format_exc()))
    return out


def batches(n: int, workers: int, max_batch: int) -> list[range]:
    """Index ranges of about four tasks per worker (load balance), at most ``max_batch`` items each."""
    size = max(1, min(max_batch, math.ceil(n / (4 * workers))))
    return [range(i, min(i + size, n)) for i in range(0, n, size)]


class LocalPool:
    """A process pool on this machine (one process: in this process, no pool)."""

    name = "local"

    def __init__(self, config: ExecutorConfig = ExecutorConfig()):
        self.config = config
        self.workers = config.workers or os.cpu_count() or 1

    def map_batched(self, fn: Callable, items: Sequence) -> Iterator[tuple[int, Any]]:
        items = list(items)
        workers = max(1, min(self.workers, len(items)))
        if workers == 1:
            for i, item in enumerate(items):
                yield i, run_batch(fn, [item])[0]
            return
        pool = ProcessPoolExecutor(workers, initializer=single_threaded)
        try:
            pending = {pool.submit(run_batch, fn, [items[i] for i in r]): r
                       for r in batches(len(items), workers, self.config.max_batch)}
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    for i, res in zip(pending.pop(fut), fut.result()):
                        yield i, res
        finally:  # normal end, Ctrl-C or the caller stopping early: drop what has not started
            pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """Batches as Ray tasks, retried when their worker dies; results through the object store."""

    name = "ray"

    def __init__(self, config: ExecutorConfig = ExecutorConfig(ray=True)):
        ray = import_ray()
        self.config = config
        if not ray.is_initialized():
            address = config.resolved_address()
            # a new local instance takes these; a cluster (or the Ray client) refuses them
            local = {"include_dashboard": False, **({"num_cpus": config.workers} if config.workers else {})}
            # Ray sets OMP_NUM_THREADS to a task's CPUs (1 here), which torch and BLAS read at import
            # "local": a new instance even when `ray start` left a cluster running on this machine
            ray.init(address=address or "local", log_to_driver=False, **(local if address is None else {}))
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._task = ray.remote(num_cpus=1, max_retries=config.max_retries)(run_batch)

    def map_batched(self, fn: Callable, items: Sequence) -> Iterator[tuple[int, Any]]:
        ray = import_ray()
        items = list(items)
        if not items:
            return
        fn_ref = ray.put(fn)
        pending = {self._task.remote(fn_ref, [items[i] for i in r]): r
                   for r in batches(len(items), self.workers, self.config.max_batch)}
        try:
            while pending:
                finished, _ = ray.wait(list(pending), num_returns=1)
                for ref in finished:
                    # copied out of the object store: it is freed at once (a whole dataset's samples do not
                    # fit it), and the arrays are writable, as the pool's are
                    for i, res in zip(pending.pop(ref), copy.deepcopy(ray.get(ref))):
                        yield i, res
        finally:  # Ctrl-C or the caller stopping early: stop the tasks still queued or running
            for ref in pending:
                ray.cancel(ref, force=True)


def import_ray():
    try:
        import ray
    except ImportError:
        raise ValueError(INSTALL_RAY) from None
    return ray


def make_executor(config: ExecutorConfig | None = None):
    """The executor ``config`` asks for: Ray when it says so or $SMIRL_RAY_ADDRESS is set, else a local pool."""
    config = config or ExecutorConfig()
    return RayExecutor(config) if config.uses_ray else LocalPool(config)
