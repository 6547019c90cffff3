"""A scenario: its road map and, per track file, the recorded tracks and their map matches.

Map matching is the cost of loading (seconds per scenario), so its result is
cached per file, keyed by the content of the CSV and of the map, the matcher's
version and its configuration; an entry is used only if its track ids, lengths and
lanelet ids agree with the file and the map (else it is recomputed).
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from roundabout_env.cache import cache_dir, file_digest, key_of, load_entry, save_entry
from roundabout_env.dataset import InteractionDataset, TrackFile, read_tracks
from roundabout_env.errors import DataError
from roundabout_env.kinematics import SG_WINDOW, savgol_operators
from roundabout_env.matching import VERSION, Match, MapMatcher, MatchConfig
from roundabout_env.matching import warm as warm_matcher
from roundabout_env.roadmap import RoadMap
from roundabout_env.tracks import Track


@dataclass(frozen=True, eq=False)
class RecordedFile:
    """One track file: its tracks and their matches, in the same order."""

    file: TrackFile
    tracks: list[Track]
    matches: list[Match]

    def track(self, track_id: int) -> Track:
        return self._by_id[track_id][0]

    def match(self, track_id: int) -> Match:
        return self._by_id[track_id][1]

    @property
    def _by_id(self) -> dict[int, tuple[Track, Match]]:
        d = self.__dict__.get("_idx")
        if d is None:
            d = {t.track_id: (t, m) for t, m in zip(self.tracks, self.matches)}
            object.__setattr__(self, "_idx", d)
        return d


@dataclass(frozen=True, eq=False)
class Scenario:
    name: str
    map: RoadMap
    files: list[RecordedFile]

    @property
    def n_tracks(self) -> int:
        return sum(len(f.tracks) for f in self.files)


def load_scenario(dataset: InteractionDataset | str | os.PathLike | None, name: str,
                  files: list[int] | None = None, config: MatchConfig = MatchConfig(),
                  progress: bool = True, workers: int | None = None, cache: bool = True) -> Scenario:
    """Load a scenario's map and track files (all, or the given indices), map-matched.

    Files whose matches are cached are read in this process; the others are matched by a pool of ``workers``
    processes (default: the CPU count) when there are more than two. Through a pool, sending the tracks and
    matches back costs more than reading a cached file (SR + EP cached: 1.8 CPU-s here, 3.1 through a pool of
    2; uncached, the pool costs 7.1 CPU-s against 4.3 here, but spreads them over the cores)."""
    ds = dataset if isinstance(dataset, InteractionDataset) else InteractionDataset(dataset)
    roadmap = ds.load_map(name)
    tfs = ds.track_files(name)
    if files is not None:
        tfs = [ds.track_file(name, i) for i in files]
    if not tfs:
        raise DataError(ds.root / "recorded_trackfiles" / name, "no vehicle_tracks_NNN.csv files in the scenario folder")
    map_path = str(ds.map_path(name))
    jobs = [(tf, map_path, config, _entry_path(tf, map_path, config) if cache else None) for tf in tfs]
    todo = [i for i, j in enumerate(jobs) if j[3] is None or not j[3][0].exists()]
    workers = min(workers or os.cpu_count() or 1, len(todo))
    if (map_path, config) not in _MATCHERS and (workers <= 1 or len(todo) <= 2 or len(todo) < len(jobs)):
        _MATCHERS[map_path, config] = MapMatcher(roadmap, config)   # here, of the map loaded above
    loaded: list[RecordedFile | None] = [None] * len(jobs)
    with tqdm(desc=f"loading {name}", unit="file", disable=not progress, total=len(jobs), leave=False) as bar:
        pool = None
        if workers > 1 and len(todo) > 2:
            # scipy.signal imported (by building one operator) and numba started once here, not in every worker
            savgol_operators(SG_WINDOW)
            warm_matcher()
            pool = ProcessPoolExecutor(workers)
        try:
            matched = {i: pool.submit(_load_file, jobs[i]) for i in todo} if pool else {}
            for i, job in enumerate(jobs):   # the cached ones (and all of them without a pool) meanwhile, here
                if i not in matched:
                    loaded[i] = _load_file(job)
                    bar.update()
            for i, future in matched.items():
                loaded[i] = future.result()
                bar.update()
        finally:
            if pool is not None:
                pool.shutdown(cancel_futures=True)
    return Scenario(name, roadmap, loaded)


_MATCHERS: dict = {}


def _entry_path(tf: TrackFile, map_path: str, config: MatchConfig) -> tuple[Path, str]:
    """The cache entry of a file's matches and its key (the content of the file and the map, the matcher's
    version and config)."""
    key = key_of({"csv": file_digest(tf.path), "map": file_digest(map_path), "version": VERSION,
                  "config": asdict(config)})
    return cache_dir("matches") / f"{tf.scenario}_{tf.index:03d}_{key}.npz", key


def _load_file(job) -> RecordedFile:
    tf, map_path, config, entry_path = job   # entry_path: (path, key) of the cached matches, None: no cache
    tracks = read_tracks(tf.path)
    mk = (map_path, config)
    if mk not in _MATCHERS:
        _MATCHERS[mk] = MapMatcher(RoadMap.load(map_path), config)
    matcher = _MATCHERS[mk]
    if entry_path is None:
        return RecordedFile(tf, tracks, matcher.match(tracks))
    path, key = entry_path
    ids = np.array([t.track_id for t in tracks], np.int64)
    lengths = np.array([len(t) for t in tracks], np.int64)

    def validate(arrays, meta):
        if not (np.array_equal(arrays["track_id"], ids) and np.array_equal(arrays["length"], lengths)):
            raise ValueError("track ids or lengths differ from the file's")
        if len(arrays["lanelet"]) != lengths.sum() or not np.isin(arrays["lanelet"], matcher.ids).all():
            raise ValueError("lanelet ids do not match the map")

    entry = load_entry(path, key, VERSION, validate)
    if entry is not None:
        lanelets = entry[0]["lanelet"].astype(np.int64)
        matches = matcher.results(tracks, np.split(lanelets, np.cumsum(lengths)[:-1]))
    else:
        matches = matcher.match(tracks)
        lanelets = np.concatenate([m.lanelet for m in matches]) if matches else np.zeros(0, np.int64)
        save_entry(path, key, VERSION, {"track_id": ids, "length": lengths, "lanelet": lanelets})
    return RecordedFile(tf, tracks, matches)
