"""Implementations of the ``smirl`` subcommands (see :mod:`irl.cli`)."""
from __future__ import annotations

import argparse
import os
from pathlib import Path


def add_common(p: argparse.ArgumentParser, scenario: bool = True) -> None:
    """--data-root, --scenario, --json, --quiet: shared by every command."""
    p.add_argument("--data-root", default=None,
                   help="INTERACTION dataset root (default: $INTERACTION_ROOT, else the embedded synthetic roundabout)")
    if scenario:
        p.add_argument("--scenario", default=None, help="scenario name (default: all, or the synthetic one)")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write the figures to this JSON file")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def dataset_and_scenarios(args):
    """The dataset from --data-root / $INTERACTION_ROOT / the embedded synthetic roundabout, and the scenarios."""
    from roundabout_env.dataset import InteractionDataset
    root = args.data_root or os.environ.get("INTERACTION_ROOT")
    if root is None:
        from roundabout_env.synthetic import default_root
        root = default_root()
    ds = InteractionDataset(root)
    if getattr(args, "scenario", None):
        ds.map_path(args.scenario)  # raises for an unknown scenario
        return ds, [args.scenario]
    return ds, [s for s in ds.scenarios if not s.startswith(".")]


def one_scenario(args):
    """The dataset and the one scenario a command works on (the synthetic roundabout's main one by default)."""
    from roundabout_env.errors import DataError
    from roundabout_env.synthetic import SYNTHETIC_SCENARIO
    ds, names = dataset_and_scenarios(args)
    if len(names) == 1:
        return ds, names[0]
    if SYNTHETIC_SCENARIO in names and not getattr(args, "scenario", None):
        return ds, SYNTHETIC_SCENARIO
    raise DataError(ds.root, f"choose one scenario with --scenario ({', '.join(names)})")
