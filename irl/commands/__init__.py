"""Implementations of the ``smirl`` subcommands; each returns a JSON-ready dict of its figures."""
from __future__ import annotations


def run(args):
    if args.command == "data":
        from . import data
        return {"summary": data.summary, "plot": data.plot}[args.action](args)
    raise ValueError(f"unknown command {args.command!r}")
