"""Reading an INTERACTION-format dataset root.

Layout::

    <root>/maps/<SCENARIO>.osm
    <root>/recorded_trackfiles/<SCENARIO>/vehicle_tracks_NNN.csv

Pedestrian and bicycle files (``pedestrian_tracks_NNN.csv``) are listed
separately and never read as vehicles.
"""
from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd

from roundabout_env.errors import DataError, DataWarning
from roundabout_env.tracks import Track

ENV_ROOT = "INTERACTION_ROOT"
COLUMNS = ("track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy",
           "psi_rad", "length", "width")
_NUMERIC = ("track_id", "frame_id", "timestamp_ms", "x", "y", "vx", "vy", "psi_rad", "length", "width")
_VEHICLE_FILE = re.compile(r"vehicle_tracks_(\d+)\.csv$")
_PEDESTRIAN_FILE = re.compile(r"pedestrian_tracks_(\d+)\.csv$")


def resolve_root(root: str | os.PathLike | None) -> Path:
    """The dataset root from an argument or ``$INTERACTION_ROOT``."""
    if root is None:
        root = os.environ.get(ENV_ROOT)
        if not root:
            raise DataError("<dataset root>", f"no dataset root given: pass --data-root or set {ENV_ROOT}")
    return Path(root).expanduser()


@dataclass(frozen=True)
class TrackFile:
    scenario: str
    index: int          # NNN in vehicle_tracks_NNN.csv
    path: Path

    @property
    def name(self) -> str:
        return f"{self.scenario}/{self.path.name}"


class InteractionDataset:
    """An INTERACTION-format dataset root: scenarios, maps and track files."""

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = resolve_root(root)
        if not self.root.is_dir():
            raise DataError(self.root, "dataset root does not exist or is not a folder")
        if not (self.root / "maps").is_dir() or not (self.root / "recorded_trackfiles").is_dir():
            raise DataError(self.root, "not an INTERACTION dataset root: expected maps/ and recorded_trackfiles/")

    def __repr__(self) -> str:
        return f"InteractionDataset({str(self.root)!r})"

    @cached_property
    def scenarios(self) -> list[str]:
        """Scenarios that have both a map and a track folder."""
        maps = {p.stem for p in (self.root / "maps").glob("*.osm")}
        tracks = {p.name for p in (self.root / "recorded_trackfiles").iterdir() if p.is_dir()}
        return sorted(maps & tracks)

    def _check(self, scenario: str) -> None:
        if scenario not in self.scenarios:
            raise DataError(self.root, f"unknown scenario {scenario!r}; available: {', '.join(self.scenarios) or 'none'}")

    def map_path(self, scenario: str) -> Path:
        self._check(scenario)
        return self.root / "maps" / f"{scenario}.osm"

    def track_files(self, scenario: str) -> list[TrackFile]:
        """The vehicle track files of a scenario, by index."""
        self._check(scenario)
        folder = self.root / "recorded_trackfiles" / scenario
        files = [TrackFile(scenario, int(m.group(1)), p) for p in folder.iterdir()
                 if (m := _VEHICLE_FILE.search(p.name))]
        return sorted(files, key=lambda f: f.index)

    def pedestrian_files(self, scenario: str) -> list[Path]:
        """Pedestrian/bicycle files: listed, never loaded as vehicles."""
        self._check(scenario)
        folder = self.root / "recorded_trackfiles" / scenario
        return sorted(p for p in folder.iterdir() if _PEDESTRIAN_FILE.search(p.name))

    def track_file(self, scenario: str, index: int) -> TrackFile:
        for f in self.track_files(scenario):
            if f.index == index:
                return f
        raise DataError(self.root / "recorded_trackfiles" / scenario,
                        f"no vehicle_tracks_{index:03d}.csv in scenario {scenario!r}")

    def load_map(self, scenario: str):
        """The scenario's :class:`~roundabout_env.roadmap.RoadMap` (cached per dataset)."""
        from roundabout_env.roadmap import RoadMap
        if scenario not in self._maps:
            self._maps[scenario] = RoadMap.load(self.map_path(scenario))
        return self._maps[scenario]

    @cached_property
    def _maps(self) -> dict:
        return {}


# plausible ranges (the recordings use local metric coordinates): anything outside is a broken row
_LIMITS = {"x": (-1e6, 1e6), "y": (-1e6, 1e6), "vx": (-200.0, 200.0), "vy": (-200.0, 200.0),
           "psi_rad": (-100.0, 100.0), "length": (0.0, 100.0), "width": (0.0, 100.0)}
_INTEGER = ("track_id", "frame_id", "timestamp_ms")


def _check_values(path: Path, df: pd.DataFrame) -> None:
    """Refuse the first row whose value is not finite, out of range, or not an integer where one is due."""
    for col in _INTEGER:
        v = df[col].to_numpy(float)
        bad = ~np.isfinite(v) | (v != np.round(v)) | (v < 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise DataError(path, f"column {col!r} must be a non-negative integer, found {v[i]!r}", row=i + 2)
    for col, (lo, hi) in _LIMITS.items():
        v = df[col].to_numpy(float)
        positive = col in ("length", "width")
        bad = ~np.isfinite(v) | (v <= lo if positive else v < lo) | (v > hi)
        if bad.any():
            i = int(np.argmax(bad))
            need = f"in (0, {hi:g}]" if positive else f"finite, in [{lo:g}, {hi:g}]"
            raise DataError(path, f"column {col!r} value {float(v[i])!r} is not plausible (must be {need})", row=i + 2)


def read_tracks(path: str | os.PathLike) -> list[Track]:
    """All agents of one ``vehicle_tracks_NNN.csv`` as :class:`Track` objects, by track id."""
    path = Path(path)
    if _PEDESTRIAN_FILE.search(path.name):
        raise DataError(path, "a pedestrian/bicycle track file, not vehicles")
    try:
        df = pd.read_csv(path, dtype={"agent_type": str})
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise DataError(path, f"not a readable CSV ({e})") from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise DataError(path, f"missing columns {', '.join(missing)} (expected {','.join(COLUMNS)})")
    if len(df) == 0:
        raise DataError(path, "no rows (only a header)")
    for col in _NUMERIC:
        vals = pd.to_numeric(df[col], errors="coerce")
        bad = vals.isna().to_numpy()
        if bad.any():
            i = int(np.argmax(bad))
            # row numbers count the header as row 1, like a spreadsheet
            raise DataError(path, f"column {col!r} has a non-numeric or empty value {df[col].iloc[i]!r}", row=i + 2)
        df[col] = vals
    _check_values(path, df)
    df = df.sort_values(["track_id", "frame_id"], kind="stable")
    tracks, single = [], []
    ids = df["track_id"].to_numpy(np.int64)
    rows = df.index.to_numpy() + 2
    cuts = np.flatnonzero(np.diff(ids)) + 1
    data = {c: df[c].to_numpy() for c in COLUMNS}
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(df)]):
        frames = data["frame_id"][lo:hi].astype(np.int64)
        if len(frames) > 1 and np.any(np.diff(frames) != 1):
            raise DataError(path, f"track {int(ids[lo])} has missing or repeated frames", row=int(rows[lo]))
        stamps = data["timestamp_ms"][lo:hi]
        if np.any(np.diff(stamps) <= 0):
            k = int(np.argmax(np.diff(stamps) <= 0)) + 1
            raise DataError(path, f"track {int(ids[lo])}: timestamp_ms does not increase with frame_id",
                            row=int(rows[lo + k]))
        if len(frames) < 2:   # no motion to estimate: skipped (and counted), not fatal
            single.append(int(ids[lo]))
            continue
        tracks.append(Track(
            track_id=int(ids[lo]),
            agent_type=str(data["agent_type"][lo]),
            frames=frames,
            xy=np.c_[data["x"][lo:hi], data["y"][lo:hi]].astype(float),
            vxy=np.c_[data["vx"][lo:hi], data["vy"][lo:hi]].astype(float),
            psi=data["psi_rad"][lo:hi].astype(float),
            length=float(data["length"][lo]),
            width=float(data["width"][lo]),
            source=str(path),
        ))
    if single:
        warnings.warn(f"{path}: skipped {len(single)} track(s) with a single frame "
                      f"(track ids {', '.join(map(str, single[:10]))}{' ...' if len(single) > 10 else ''})",
                      DataWarning, stacklevel=2)
    return tracks
