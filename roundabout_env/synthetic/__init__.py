"""A synthetic INTERACTION-format roundabout: a Lanelet2 map and simulated traffic, generated on demand.

The real dataset cannot be redistributed, so this is the embedded default data of every command
and the data of most tests. ``make_synthetic_dataset(root)`` writes::

    root/maps/SMIRL_Synthetic_Roundabout.osm
    root/recorded_trackfiles/SMIRL_Synthetic_Roundabout/vehicle_tracks_000.csv

``default_root()`` holds three: that one, a smaller busier one and a two-lane one (unseen by training).
"""
from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import tempfile
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from roundabout_env.synthetic.config import ARMS, SyntheticConfig
from roundabout_env.synthetic.geometry import RoundaboutGeometry
from roundabout_env.synthetic.map import write_map
from roundabout_env.synthetic.routes import RouteSet
from roundabout_env.cache import CacheWarning, cache_dir, file_digest, write_text
from roundabout_env.synthetic.traffic import Simulation, simulate, track_table, write_tracks_csv

SYNTHETIC_SCENARIO = "SMIRL_Synthetic_Roundabout"
# a second, smaller and busier roundabout in the same root: the "unseen" scenario of the
# generalization experiment on the embedded data
UNSEEN_SCENARIO = "SMIRL_Synthetic_Roundabout_Small"
UNSEEN_CONFIG = SyntheticConfig(ring_radius=14.0, entry_radius=12.0, arrival_rates=(0.12, 0.12, 0.12, 0.12),
                                desired_speed=(7.0, 10.0))
# a two-lane ring with two-lane arms, lane changes on the arms and in the ring: the unseen multi-lane
# roundabout; a short recording, so that it adds a handful of demonstrations to `smirl demo`
TWO_LANE_SCENARIO = "SMIRL_Synthetic_Roundabout_TwoLane"
TWO_LANE_CONFIG = SyntheticConfig(ring_radius=22.0, lane_width=3.5, arm_offset=2.5, entry_radius=16.0,
                                  ring_lanes=2, arm_lanes=2, arrival_rates=(0.2, 0.15, 0.2, 0.15))
TWO_LANE_DURATION = 60.0       # s
GENERATOR_VERSION = 3          # bump when the map or traffic change, so cached datasets are rebuilt
DEFAULT_SEED = 0

__all__ = ["SYNTHETIC_SCENARIO", "UNSEEN_SCENARIO", "UNSEEN_CONFIG", "TWO_LANE_SCENARIO", "TWO_LANE_CONFIG",
           "TWO_LANE_DURATION", "GENERATOR_VERSION", "SyntheticConfig", "RoundaboutGeometry", "RouteSet",
           "Simulation", "make_synthetic_dataset", "simulate_traffic", "default_root", "ARMS"]


def simulate_traffic(seed: int = 0, duration: float = 300.0, config: SyntheticConfig | None = None) -> Simulation:
    """The simulated traffic (with its ground truth: routes, drivers, arc lengths) without writing files."""
    config = config or SyntheticConfig()
    if duration <= 0:
        raise ValueError(f"duration must be positive, got {duration!r}")
    routes = RouteSet(RoundaboutGeometry(config), config.smoothing, config.merge_lookahead)
    return simulate(routes, config, duration, seed)


def make_synthetic_dataset(root: str | os.PathLike, seed: int = 0, duration: float = 300.0,
                           config: SyntheticConfig | None = None, name: str = SYNTHETIC_SCENARIO) -> Path:
    """Write a synthetic scenario's map and one track file under ``root``; returns ``root``.

    Deterministic: the same seed, duration and config give byte-identical files.
    """
    config = config or SyntheticConfig()
    root = Path(root)
    sim = simulate_traffic(seed, duration, config)
    write_map(root / "maps" / f"{name}.osm", sim.routes.geometry)
    write_tracks_csv(root / "recorded_trackfiles" / name / "vehicle_tracks_000.csv", track_table(sim))
    return root


MANIFEST = "manifest.json"   # the content hash of every file, written after generation, checked on use


def default_root(seed: int = DEFAULT_SEED) -> Path:
    """The embedded default dataset root, generated on first use and reused afterwards.

    Its folder name carries the generator version and the seed. It is built in a temporary
    folder beside it and renamed into place, so concurrent first uses do not see half a dataset.
    Every use checks the files against the manifest written at generation: a cut or missing
    file (a deleted map, say) makes it regenerate the whole root, with a warning.
    """
    final = cache_dir() / f"synthetic-v{GENERATOR_VERSION}-seed{seed}"  # $SMIRL_CACHE or ~/.cache/smirl-roundabout
    problem = _verify(final)
    if problem is None:
        return final
    if final.exists():
        warnings.warn(f"embedded synthetic data {final}: {problem}; regenerating it", CacheWarning, stacklevel=2)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}-", dir=final.parent))
    old = None
    try:
        _make_scenarios(tmp, [dict(seed=seed), dict(seed=seed + 1, config=UNSEEN_CONFIG, name=UNSEEN_SCENARIO),
                              dict(seed=seed + 2, duration=TWO_LANE_DURATION, config=TWO_LANE_CONFIG,
                                   name=TWO_LANE_SCENARIO)])
        files = sorted(p for p in tmp.rglob("*") if p.is_file())
        write_text(tmp / MANIFEST, json.dumps({str(p.relative_to(tmp)): file_digest(p) for p in files}, indent=1))
        if final.exists():   # move the broken copy aside first (a rename is atomic, a removal is not)
            old = Path(tempfile.mkdtemp(prefix=f".{final.name}-old-", dir=final.parent))
            os.replace(final, old / final.name)
        try:
            os.rename(tmp, final)
        except OSError:
            if _verify(final) is not None:     # another process won the race only if it left a dataset
                raise
    finally:
        for leftover in (tmp, old):
            if leftover is not None and leftover.exists():
                shutil.rmtree(leftover, ignore_errors=True)
    return final


def _make_scenarios(root: Path, scenarios: list[dict]) -> None:
    """:func:`make_synthetic_dataset` of each scenario (its keyword arguments) into ``root``, one process
    each: the simulations are independent, seconds each, and the first ``smirl demo`` waits for all of them.
    One after another in this process where it cannot have children (a daemonic worker, e.g. SB3's
    SubprocVecEnv making the env on an empty cache) or would spawn (re-importing the caller's script)."""
    if (len(scenarios) == 1 or (os.cpu_count() or 1) == 1 or multiprocessing.current_process().daemon
            or multiprocessing.get_start_method() != "fork"):
        for kwargs in scenarios:
            make_synthetic_dataset(root, **kwargs)
        return
    with ProcessPoolExecutor(len(scenarios)) as pool:
        for done in [pool.submit(make_synthetic_dataset, root, **kwargs) for kwargs in scenarios]:
            done.result()


def _verify(root: Path) -> str | None:
    """What is wrong with a generated root (None: every file of its manifest is there, unchanged)."""
    try:
        manifest = json.loads((root / MANIFEST).read_text())
    except (OSError, ValueError):
        return "no readable manifest"
    for name, digest in manifest.items():
        path = root / name
        if not path.is_file():
            return f"{name} is missing"
        if file_digest(path) != digest:
            return f"{name} differs from the generated file"
    return None
