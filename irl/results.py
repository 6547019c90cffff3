"""Result files: the one format in which studies and benchmarks hand their figures to the docs.

A result file is a small JSON document in ``results/`` (committed; it holds figures, never dataset
content). It says what produced it, so that a table generated from it can be checked for staleness:

- ``command``: the command line that made it (run it again to refresh the file);
- ``commit``: the git commit of the tree that ran it (``-dirty`` when it had uncommitted changes);
- ``code``: the source paths the figures depend on, and ``code_digest``, a digest of those files'
  contents: when it no longer matches the tree, the tables made from the file are stale;
- ``data``, ``seeds``, ``machine``, ``created``;
- ``tables``: ``{name: {"columns": [...], "rows": [[cell, ...], ...], "note": "..."}}``, cells as the
  producer prints them (strings carry their own rounding), so a rendered table shows what was measured.

:func:`write_result` writes one; :func:`read_result` reads and checks one; :func:`is_stale` compares its
digest with the tree.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import platform
import subprocess
import sys
from pathlib import Path
from typing import Mapping, Sequence

from roundabout_env.cache import atomic_path

SCHEMA = 1
REPO_ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = REPO_ROOT / "results"


def code_digest(paths: Sequence[str], root: Path = REPO_ROOT) -> str:
    """Digest of the contents of the ``.py`` files at ``paths`` (files or folders, relative to ``root``)."""
    h = hashlib.sha256()
    for rel in sorted(set(paths)):
        p = root / rel
        if not p.exists():
            raise FileNotFoundError(f"code path {rel!r} named by a result does not exist under {root}")
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p]
        for f in files:
            h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True,
                              check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def _commit() -> str:
    head = _git("rev-parse", "--short=12", "HEAD") or "unknown"
    return head + ("-dirty" if _git("status", "--porcelain", "--untracked-files=no") else "")


def _machine() -> str:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model or platform.processor() or platform.machine()}, Python {platform.python_version()}"


def _this_command() -> str:
    """This process's command line, the script named relative to the repository (or by its name)."""
    argv0 = Path(sys.argv[0]).resolve()
    try:
        head = str(argv0.relative_to(REPO_ROOT))
        head = "smirl" if head == "irl/cli.py" else f"python {head}" if head.endswith(".py") else head
    except ValueError:
        head = argv0.name
    return " ".join([head, *sys.argv[1:]])


def _check_tables(tables: Mapping[str, Mapping]) -> None:
    for name, t in tables.items():
        cols, rows = t.get("columns"), t.get("rows")
        if not isinstance(cols, (list, tuple)) or not isinstance(rows, (list, tuple)):
            raise ValueError(f"result table {name!r} needs 'columns' and 'rows' lists")
        for i, r in enumerate(rows):
            if len(r) != len(cols):
                raise ValueError(f"result table {name!r} row {i} has {len(r)} cells for {len(cols)} columns")


def write_result(name: str, tables: Mapping[str, Mapping], *, command: str | None = None,
                 code: Sequence[str], data: object = None, seeds: Sequence[int] | None = None,
                 out_dir: Path | str | None = None, extra: Mapping | None = None) -> Path:
    """Write ``<out_dir>/<name>.json`` (default ``results/``) and return its path.

    ``code`` names the source paths the figures depend on (e.g. ``["roundabout_env/env",
    "benchmarks/bench_closed_loop.py"]``); ``command`` defaults to this process's command line.
    """
    _check_tables(tables)
    doc = {
        "schema": SCHEMA, "name": name,
        "command": command or _this_command(),
        "commit": _commit(), "code": sorted(set(code)), "code_digest": code_digest(code),
        "data": data, "seeds": list(seeds) if seeds is not None else None,
        "machine": _machine(), "created": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "tables": {k: {"columns": list(v["columns"]), "rows": [list(r) for r in v["rows"]],
                       **({"note": v["note"]} if v.get("note") else {})} for k, v in tables.items()},
        **(dict(extra) if extra else {}),
    }
    path = Path(out_dir or RESULTS_DIR) / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=1, ensure_ascii=False) + "\n")
    return path


def read_result(path: Path | str) -> dict:
    """A result file, checked: a clear error naming the file when it is not one."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a readable result file ({e})") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ValueError(f"{path}: not a result file of schema {SCHEMA}")
    for key in ("name", "command", "code", "code_digest", "tables"):
        if key not in doc:
            raise ValueError(f"{path}: result file without {key!r}")
    _check_tables(doc["tables"])
    return doc


def is_stale(doc: Mapping, root: Path = REPO_ROOT) -> bool:
    """True when the code the result names has changed since it was made (or no longer exists)."""
    try:
        return code_digest(doc["code"], root) != doc["code_digest"]
    except FileNotFoundError:
        return True
