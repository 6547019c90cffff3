"""The ``smirl`` command line.

Errors a user can cause (a missing dataset root, an unknown scenario, a malformed
file) print one line on stderr and exit with status 2, never a traceback.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from roundabout_env.errors import DataError


def _common(p: argparse.ArgumentParser, scenario: bool = True) -> None:
    p.add_argument("--data-root", default=None,
                   help="INTERACTION dataset root (default: $INTERACTION_ROOT, else the embedded synthetic roundabout)")
    if scenario:
        p.add_argument("--scenario", default=None, help="scenario name (default: all / the synthetic one)")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write the figures to this JSON file")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="smirl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="inspect a dataset: scenarios, tracks, demonstrations")
    dsub = data.add_subparsers(dest="action", required=True)
    s = dsub.add_parser("summary", help="scenarios, files, tracks, NID/ID counts, splits, feature statistics")
    _common(s)
    pl = dsub.add_parser("plot", help="the map with the selected demonstrations")
    _common(pl)
    pl.add_argument("--kind", choices=("NID", "ID", "both"), default="both")
    pl.add_argument("-o", "--output", type=Path, required=True, help="PNG file to write")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        from .commands import run
        result = run(args)
    except (DataError, FileNotFoundError, KeyError, ValueError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"smirl: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("smirl: interrupted", file=sys.stderr)
        return 130
    if getattr(args, "json", None) and result is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2, default=_jsonable))
    return 0


def _jsonable(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def timer():
    t0 = time.perf_counter()
    return lambda: time.perf_counter() - t0
