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


def add_config_options(p: argparse.ArgumentParser, plugins: bool = False) -> None:
    """--set KEY.PATH=VALUE (any config field, typed) and, for commands that run methods, --plugin MODULE."""
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a config field, e.g. sampler.speed.n_caps=4, redistribution.n_samples=200 "
                        "or SMIRL.l1=0.01 (repeatable; parsed to the field's type)")
    if plugins:
        p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                       help="import MODULE first (it may register IRL methods with irl.register_method)")


def load_plugins(args) -> None:
    import importlib
    for name in getattr(args, "plugin", None) or []:
        try:
            importlib.import_module(name)
        except ImportError as e:
            raise ValueError(f"--plugin {name}: cannot import it ({e})") from None


def config_overrides(args, methods: tuple[str, ...] = ()) -> dict:
    """The typed configs a command runs with, from ``--set``: ``{"sampler": SamplerConfig, "redistribution":
    RedistributionConfig, "methods": {name: overrides}}``."""
    import dataclasses

    from irl.learning.sample_features import RedistributionConfig
    from irl.learning.trainer import make_trainer
    from irl.sampler import SamplerConfig
    from roundabout_env.configs import merge_config, parse_assignments
    roots = {"sampler": SamplerConfig(), "redistribution": RedistributionConfig()}
    for m in methods:
        config = getattr(make_trainer(m), "config", None)
        roots[m] = config if dataclasses.is_dataclass(config) else None
    parsed = parse_assignments(getattr(args, "set", None) or [], roots)
    for m in methods:   # a method's overrides are checked (typed) by building its trainer once
        if m in parsed:
            make_trainer(m, parsed[m])
    return {"sampler": merge_config(roots["sampler"], parsed.get("sampler"), "sampler"),
            "redistribution": merge_config(roots["redistribution"], parsed.get("redistribution"), "redistribution"),
            "methods": {m: parsed[m] for m in methods if m in parsed}}
