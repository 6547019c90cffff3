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


def add_executor(p: argparse.ArgumentParser) -> None:
    """--ray [ADDRESS]: run the sampling on Ray instead of the local process pool."""
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="sample on Ray: the cluster at ADDRESS (auto, ray://host:port), else $SMIRL_RAY_ADDRESS, "
                        "else a local instance (needs pip install -e \".[ray]\")")


def executor_config(args):
    """The ExecutorConfig of --ray / --workers; fails in one line when Ray is asked for but not installed."""
    from irl.executor import ExecutorConfig, import_ray
    ray = getattr(args, "ray", None)
    cfg = ExecutorConfig(ray=ray is not None, address=ray or None, workers=getattr(args, "workers", None))
    if cfg.uses_ray:
        import_ray()
    return cfg
