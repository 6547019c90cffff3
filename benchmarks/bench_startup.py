"""What every ``smirl`` command pays before it starts: importing the command line and building its parser,
each in a fresh interpreter (best of ``--repeat``), and which of the heavy modules that left imported.

    PYTHONPATH=$PWD python benchmarks/bench_startup.py [--repeat 3]

Prints wall and CPU seconds (user + system of the child interpreter) beside the machine reference workload
of ``bench_pipeline.py`` and the load average: compare times only against a run of the previous code on the
same machine in the same hour.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from bench_pipeline import machine_reference

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "stable_baselines3", "baselines", "scipy.signal", "scipy.stats", "scipy.optimize", "pandas",
         "numba", "matplotlib", "gymnasium", "highway_env")
PROBE = """
import json, resource, sys, time
t = time.perf_counter()
from irl.cli import build_parser
build_parser()
wall = time.perf_counter() - t
r = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"wall": wall, "cpu": r.ru_utime + r.ru_stime, "imported": [m for m in HEAVY if m in sys.modules]}))
"""


def probe() -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code = f"HEAVY = {HEAVY!r}\n{PROBE}"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    print(f"machine reference workload: {machine_reference():.3f} s; load average {os.getloadavg()[0]:.1f}")
    runs = [probe() for _ in range(args.repeat)]
    best = min(runs, key=lambda r: r["wall"])
    print(f"import irl.cli + build_parser(): best of {args.repeat} {best['wall']:.2f} s wall (the import and "
          f"parser), {best['cpu']:.2f} CPU-s (the whole interpreter); all runs: "
          + ", ".join(f"{r['wall']:.2f} s / {r['cpu']:.2f} CPU-s" for r in runs))
    print(f"heavy modules imported: {', '.join(best['imported']) or 'none'}; not imported: "
          f"{', '.join(m for m in HEAVY if m not in best['imported'])}")


if __name__ == "__main__":
    main()
