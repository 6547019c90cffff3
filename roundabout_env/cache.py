"""The on-disk cache (``$SMIRL_CACHE`` or ``~/.cache/smirl-roundabout``) and the one way files are written.

Every cache and every result file goes through :func:`atomic_path`: the content is written to a
unique temporary file in the target's folder and renamed over the target, so readers never see a
partial file and two processes writing the same entry never collide. Cache entries are ``.npz``
archives written by :func:`save_entry`, with a JSON header that carries a format version, the key
and a checksum of every array; :func:`load_entry` returns ``None`` (with one warning line) for an
entry that does not load or does not validate, so that the caller recomputes it: a cache entry is
never trusted and never fatal.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
import warnings
import zipfile
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

CACHE_ENV = "SMIRL_CACHE"
KINDS = ("samples", "matches")   # the cache's entry folders (the synthetic data sits beside them)
TMP_MARK = ".tmp"                # in the names of temporary files (left only by a killed run)


class CacheWarning(UserWarning):
    """A cache entry was discarded (it is recomputed)."""


def cache_root() -> Path:
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "smirl-roundabout").expanduser()


def cache_dir(*parts: str) -> Path:
    path = cache_root().joinpath(*parts)
    path.mkdir(parents=True, exist_ok=True)
    return path


def key_of(obj) -> str:
    """A short stable hash of a JSON-serialisable object."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def file_digest(path: str | os.PathLike) -> str:
    """A hash of a file's bytes (what identifies its content; path, size and mtime do not)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:32]


def array_digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    h = hashlib.sha1(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:16]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path to write ``path``'s content to; renamed over ``path`` when the block succeeds.

    The temporary name is unique (several processes may write the same target) and keeps the
    target's suffix (writers such as matplotlib choose the format by it); on an error it is removed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f"{TMP_MARK}{path.suffix}", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def check_writable(path: str | os.PathLike, option: str = "output", folder: bool = False) -> Path:
    """Refuse, before any work, an output that could not be written: a folder where a file is expected
    (or a file where a folder is), or a place in a folder that is not writable or cannot be created."""
    path = Path(path).expanduser()
    if not folder and path.is_dir():
        raise ValueError(f"{option} {path}: is a folder, expected a file name")
    if folder and path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path}: is a file, expected a folder")
    parent = path if folder else path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path}: cannot write in {parent}")
    return path


# --- cache entries -------------------------------------------------------------------------------

def narrowed(a: np.ndarray) -> np.ndarray:
    """``a`` as float32 when that holds every float64 value bit for bit (e.g. :func:`reduced_precision`
    arrays), else ``a``: half the bytes to write and read back."""
    if a.dtype != np.float64 or a.size == 0:
        return a
    with np.errstate(over="ignore"):   # values beyond float32's range: not narrowed (inf != value)
        a32 = a.astype(np.float32)
    return a32 if np.array_equal(a32.astype(np.float64).view(np.int64), a.view(np.int64)) else a


def save_entry(path: str | os.PathLike, key: str, version: int, arrays: dict[str, np.ndarray],
               meta: dict | None = None) -> Path:
    """Write a cache entry atomically: an .npz (np.load reads it) of the arrays, stored uncompressed, and a
    JSON header written last with every array's dtype, shape and the CRC-32 the zip computed of it.

    Uncompressed because deflating cost about as much as sampling the set (0.16 s of CPU per SR NID set at
    zlib level 1, and 0.07 s to inflate it again), for files 1.75x smaller than these (5.0 against 8.7 MB;
    float32-exact arrays are stored as float32, :func:`narrowed`)."""
    header = {"version": version, "key": key, "meta": meta or {}, "arrays": {}}
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as z:
            for name, a in arrays.items():
                a = np.asarray(a)
                stored = narrowed(a)
                with z.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.ascontiguousarray(stored), allow_pickle=False)
                header["arrays"][name] = {"dtype": a.dtype.str, "shape": list(a.shape),
                                          "crc": z.getinfo(f"{name}.npy").CRC}
            with z.open("__header__.npy", "w") as f:
                np.lib.format.write_array(f, np.array(json.dumps(header)), allow_pickle=False)
    return Path(path)


def load_entry(path: str | os.PathLike, key: str | None, version: int,
               validate: Callable[[dict[str, np.ndarray], dict], None] | None = None
               ) -> tuple[dict[str, np.ndarray], dict] | None:
    """(arrays, meta) of a cache entry, or None when it is absent; an entry that does not load, has
    another version or key (None: any), fails a checksum or ``validate`` (which raises ValueError/KeyError) is
    discarded with a :class:`CacheWarning`.

    The checksums: the zip checks every member's bytes against its CRC-32 as it reads them, and the header
    says which CRC each array's member must have (so an archive rewritten with other arrays fails too)."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["__header__"]))
            if header.get("version") != version:
                raise ValueError(f"format version {header.get('version')}, expected {version}")
            if key is not None and header.get("key") != key:
                raise ValueError("written for another key")
            arrays = {}
            for name, info in header["arrays"].items():
                if "crc" in info and z.zip.getinfo(f"{name}.npy").CRC != info["crc"]:
                    raise ValueError(f"array {name!r} does not match its checksum")
                a = z[name]
                if a.dtype.str != info["dtype"]:
                    a = a.astype(info["dtype"])   # narrowed: exact by construction
                if list(a.shape) != info["shape"]:
                    raise ValueError(f"array {name!r} has shape {list(a.shape)}, its header says {info['shape']}")
                arrays[name] = a
        if validate is not None:
            validate(arrays, header["meta"])
    except Exception as e:   # noqa: BLE001 -- whatever is wrong with an entry, it is recomputed, never trusted
        reason = f"{type(e).__name__}: {e}".splitlines()[0][:200]
        warnings.warn(f"discarding cache entry {path} ({reason}); recomputing it", CacheWarning, stacklevel=2)
        with contextlib.suppress(OSError):
            path.unlink()
        return None
    return arrays, header["meta"]


def cache_info() -> dict:
    """The cache's location and, per kind, its entries and bytes (temporary files left by killed runs too)."""
    root = cache_root()
    out = {"location": str(root), "kinds": {}}
    for kind in KINDS:
        files = [p for p in (root / kind).glob("*")] if (root / kind).is_dir() else []
        entries = [p for p in files if TMP_MARK not in p.name]
        out["kinds"][kind] = {"entries": len(entries), "bytes": sum(p.stat().st_size for p in entries),
                              "temporary": len(files) - len(entries)}
    return out


def clear_cache(kinds: tuple[str, ...] = KINDS) -> dict[str, int]:
    """Remove every entry (and temporary file) of the given kinds; the count removed per kind."""
    root = cache_root()
    removed = {}
    for kind in kinds:
        if kind not in KINDS:
            raise ValueError(f"unknown cache kind {kind!r}; kinds: {', '.join(KINDS)}")
        n = 0
        for p in (root / kind).glob("*") if (root / kind).is_dir() else []:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
                n += 1
        removed[kind] = n
    return removed


def reduced_precision(a: np.ndarray, bits: int = 23) -> np.ndarray:
    """float64 values with the mantissa cut to ``bits`` (float32's, by default), towards zero.

    For arrays that are stored but never enter a feature: the cut low bytes cost nothing once
    packed, and towards zero keeps every bound a value met (``0 <= v <= v_max``). Fresh results
    go through the same cut, so that cached and uncached runs agree exactly.
    """
    a = np.ascontiguousarray(a, dtype=np.float64)
    mask = np.int64(-1) << np.int64(52 - bits)
    return (a.view(np.int64) & mask).view(np.float64)
