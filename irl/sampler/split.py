"""Sampling a whole split: in parallel across demonstrations, with a progress bar, cached on disk.

The cache (``samples/`` under ``$SMIRL_CACHE`` or ``~/.cache/smirl-roundabout``) holds one ``.npz`` per
demonstration, named by a digest of the demonstration (its key and a hash of its arrays), the
sampler config and the seed, so that every method and every rerun reuses the same samples and a
change of data, parameters or seed never serves stale ones.
"""
from __future__ import annotations

import os
import re
import zlib
from contextlib import closing
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from irl.executor import ExecutorConfig, Failure, make_executor, raise_failures
from irl.sampler.config import SamplerConfig
from irl.sampler.kernels import warm
from irl.sampler.sampleset import FORMAT_VERSION, SampleSet
from irl.sampler.steps import sample_protocols
from roundabout_env.cache import array_digest, key_of
from roundabout_env.cache import cache_dir as project_cache


def cache_dir(path=None) -> Path:
    """The sample cache directory: ``path``, else ``samples/`` in the project cache ($SMIRL_CACHE)."""
    if path is None:
        return project_cache("samples")
    return Path(path)


def demo_digest(demo) -> str:
    """A hash of everything the sampler reads from a demonstration."""
    arrays = [demo.xy, demo.reference.xy, demo.reference.left_width, demo.reference.right_width,
              demo.agents.xy, demo.agents.heading, demo.agents.valid, demo.agents.length, demo.agents.width,
              np.array([demo.length, demo.width, demo.v_des])]
    if demo.interaction is not None:
        it = demo.interaction
        arrays += [it.other_xy, it.conflict_xy, it.other_s,
                   np.array([it.other_id, it.other_length, it.other_width, it.ego_s0, it.ego_first], float)]
    return key_of([demo.key, *map(array_digest, arrays)])


def demo_seed(seed: int, key: str) -> np.random.Generator:
    """The generator of one demonstration: independent of the order and the set of demonstrations."""
    return np.random.default_rng([int(seed), zlib.crc32(key.encode())])


def entry_key(demo, config: SamplerConfig, seed: int) -> str:
    """What a cached sample set is for: the demonstration (key and content), the sampler config, the seed."""
    return f"{demo.key}|" + key_of([demo_digest(demo), config.hash, int(seed), FORMAT_VERSION])


def cache_path(demo, config: SamplerConfig, seed: int, directory=None) -> Path:
    tag = entry_key(demo, config, seed).rsplit("|", 1)[1]
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", demo.key)
    return cache_dir(directory) / f"{safe}-{tag}.npz"


@dataclass(frozen=True)
class StoredSet:
    """A set a worker wrote to the cache, as it travels back to the driver: the entry's path and key, not the
    set's arrays (tens of MB each, pickled through a pipe and held in the driver's memory)."""

    path: Path
    entry_key: str


def _one(demo, config: SamplerConfig, seed: int, directory=None, prepare=None, companions=(),
         handle: bool = False) -> SampleSet | StoredSet:
    """The set of one demonstration; ``prepare(demo, set)`` runs on it in the worker (e.g. computing the
    features the caller will need, remembered on the set); with ``directory``, the set (and what prepare
    remembered) is then also written to the cache there, by the worker, in parallel, and with ``handle`` only
    its :class:`StoredSet` is returned. With ``directory``, the sets of the ``companions`` configs not cached
    yet are sampled alongside (sharing what they have in common with it:
    :func:`~irl.sampler.steps.sample_protocols`), prepared and written there too, not returned."""
    configs = (config, *(c for c in companions if directory is not None and c.hash != config.hash
                         and not cache_path(demo, c, seed, directory).exists()))
    try:
        sets = [replace(ss, seed=int(seed)) for ss in sample_protocols(demo, configs, demo_seed(seed, demo.key))]
    except Exception:
        if len(configs) == 1:
            raise
        # a companion that fails must not take the requested set down with it: sample that one alone, and
        # leave the companion to its own study, which reports its failure under its own protocol
        configs = configs[:1]
        sets = [replace(sample_protocols(demo, configs, demo_seed(seed, demo.key))[0], seed=int(seed))]
    for cfg, ss in zip(configs, sets):
        if prepare is not None:   # first: the features it remembers are stored in the entry too
            prepare(demo, ss)
        if directory is not None:
            ss.save(cache_path(demo, cfg, seed, directory), entry_key(demo, cfg, seed))
    if handle and directory is not None:
        return StoredSet(cache_path(demo, config, seed, directory), entry_key(demo, config, seed))
    return sets[0]


def sample_split(demos, config: SamplerConfig | None = None, seed: int = 0, workers: int | None = None,
                 cache: bool | str | os.PathLike = True, progress: bool = True,
                 executor: ExecutorConfig | None = None, prepare=None,
                 companions: tuple[SamplerConfig, ...] = ()) -> dict[str, SampleSet]:
    """SampleSets of ``demos`` keyed by demonstration key (in the demos' order).

    workers: processes (default: the CPU count; 1 runs in this process). cache: True for the
    default directory, a path for another one, False to neither read nor write. executor: where the
    work runs (default: a local pool of ``workers``, or Ray when $SMIRL_RAY_ADDRESS is set); each
    demonstration is saved as soon as it arrives, and the ones that raised are reported by key at the end.
    prepare: a picklable ``f(demo, sample_set)`` run on each newly sampled set where it was sampled (in the
    workers), e.g. :func:`irl.learning.sample_features.remember_features`; cached sets are returned as loaded
    (with the features stored in their entries), and so are the new sets the workers wrote to the cache (but
    read whole: they do not need the cache's files afterwards).
    companions: other configs of the same demonstrations (e.g. the other protocols, which share the paths and
    suggestions) whose missing sets the workers sample alongside each new set and write to the cache, for a
    later call to read; only where the workers write the cache (a local pool, ``cache`` not False), else ignored.
    """
    config = config or SamplerConfig()
    demos = list(demos)
    keys = [d.key for d in demos]
    if len(set(keys)) != len(keys):
        raise ValueError("demonstration keys are not unique: " + ", ".join(sorted({k for k in keys if keys.count(k) > 1})))
    directory = None if cache is False else (None if cache is True else cache)
    out: dict[str, SampleSet] = {}
    todo = []
    for d in demos:
        if cache is not False:   # an entry that does not load or validate is recomputed (with a warning)
            found = SampleSet.load(cache_path(d, config, seed, directory), entry_key(d, config, seed))
            if found is not None:
                out[d.key] = found
                continue
        todo.append(d)
    # longest horizons first (a set's arrays grow with its frames), so that the pool's last tasks are short
    # ones and the slow few do not decide the tail; every set has its own seed: the order changes no result
    todo.sort(key=lambda d: -d.n)
    bar = tqdm(total=len(todo), desc="sampling", unit="demo", disable=not progress or not todo)
    if cache is not False and todo:
        cache_dir(directory).mkdir(parents=True, exist_ok=True)
    failed: dict[str, Failure] = {}
    if todo:
        ex = make_executor(executor or ExecutorConfig(workers=workers))
        warm()   # the compiled kernels, loaded before the pool forks: every worker inherits them
        # local workers share this filesystem: they write the entries themselves; Ray nodes may not, so for
        # Ray the driver writes them
        worker_saves = cache is not False and ex.name == "local"
        results = ex.map_batched(partial(_one, config=config, seed=seed,
                                         directory=cache_dir(directory) if worker_saves else None,
                                         prepare=prepare, companions=tuple(companions) if worker_saves else (),
                                         handle=True),
                                 todo)
        with closing(results):  # Ctrl-C or an error here stops the workers at once
            for i, ss in results:
                d = todo[i]
                bar.update()
                if isinstance(ss, Failure):
                    failed[d.key] = ss
                    continue
                if isinstance(ss, StoredSet):   # read as a cached rerun reads it (sampled and saved here if not)
                    ss = (SampleSet.load(ss.path, ss.entry_key, whole=True)
                          or _one(d, config, seed, cache_dir(directory), prepare=prepare))
                out[d.key] = ss
                if cache is not False and not worker_saves:  # saved at once: a driver crash never loses it
                    ss.save(cache_path(d, config, seed, directory), entry_key(d, config, seed))
    bar.close()
    raise_failures("sampling", failed)
    return {k: out[k] for k in keys}
