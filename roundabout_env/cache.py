"""The on-disk cache: ``$SMIRL_CACHE`` or ``~/.cache/smirl-roundabout``."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path


def cache_dir(*parts: str) -> Path:
    root = Path(os.environ.get("SMIRL_CACHE") or Path.home() / ".cache" / "smirl-roundabout")
    path = root.joinpath(*parts)
    path.mkdir(parents=True, exist_ok=True)
    return path


def file_stamp(path: str | os.PathLike) -> dict:
    """What identifies a file's content cheaply: absolute path, size and modification time."""
    st = os.stat(path)
    return {"path": str(Path(path).resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def key_of(obj) -> str:
    """A short stable hash of a JSON-serialisable object."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]
