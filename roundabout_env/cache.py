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
import io
import json
import os
import struct
import tempfile
import warnings
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

CACHE_ENV = "SMIRL_CACHE"
KINDS = ("samples", "matches", "episodes")   # the cache's entry folders (the synthetic data sits beside them)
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


class DamagedEntry(ValueError):
    """A member of an opened entry, read after the opening (see :func:`open_entry`'s ``deferred``), failed its
    checksum or could not be read: the entry is removed (a later run recomputes it) and what needed it stops."""


@dataclass(frozen=True)
class _Member:
    offset: int        # of the member's bytes (its .npy header) in the file
    data: int          # of the array's bytes
    size: int          # of the member (.npy header + array)
    crc: int           # the CRC-32 the header records
    dtype: np.dtype    # as stored
    shape: tuple


class Entry(Mapping):
    """An opened cache entry: its meta and its arrays, ``entry[name]`` in the dtype they were saved with.

    Every member was read and checked against its CRC-32 when the entry was opened, except the ``deferred``
    ones: those are read (and checked) on their first use, :meth:`stored`, and raise :class:`DamagedEntry`."""

    def __init__(self, path: Path, header: dict, read: dict[str, np.ndarray], deferred: dict[str, _Member],
                 identity: tuple):
        self.path, self.meta, self._identity = path, header["meta"], identity
        self._dtypes = {n: np.dtype(i["dtype"]) for n, i in header["arrays"].items()}
        self._read, self._deferred = read, deferred

    def __getitem__(self, name: str) -> np.ndarray:
        a = self.stored(name)
        return a if a.dtype == self._dtypes[name] else a.astype(self._dtypes[name])   # narrowed: exact

    def __iter__(self):
        return iter(self._dtypes)

    def __len__(self) -> int:
        return len(self._dtypes)

    def shape(self, name: str) -> tuple:
        return self._read[name].shape if name in self._read else self._deferred[name].shape

    def dtype(self, name: str) -> np.dtype:
        """The dtype ``name`` was saved with (:meth:`stored` may return it narrowed to float32)."""
        return self._dtypes[name]

    def stored(self, name: str) -> np.ndarray:
        """The array as stored (float32 where it was narrowed); a deferred one is read and checked now."""
        if name not in self._read:
            member = self._deferred[name]
            try:
                with open(self.path, "rb") as f:
                    if _identity(f) != self._identity:   # replaced since: this entry's bytes are gone
                        raise DamagedEntry(f"cache entry {self.path} was replaced after it was opened; rerun")
                    self._read[name] = _read_member(f, name, member)
            except DamagedEntry:
                raise
            except (OSError, ValueError) as e:
                warnings.warn(f"discarding cache entry {self.path} ({e}); it is recomputed by the next run",
                              CacheWarning, stacklevel=2)
                with contextlib.suppress(OSError):
                    self.path.unlink()
                raise DamagedEntry(f"cache entry {self.path}: array {name!r} read after opening: {e}") from e
            del self._deferred[name]
        return self._read[name]


def _identity(f) -> tuple:
    st = os.fstat(f.fileno())
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


def _members(f, z: zipfile.ZipFile) -> dict[str, _Member]:
    """Where each member's array is: the zip's local headers and the .npy headers (members must be stored)."""
    out = {}
    for info in z.infolist():
        name = info.filename.removesuffix(".npy")
        if info.compress_type != zipfile.ZIP_STORED:
            raise ValueError(f"member {info.filename} is compressed: not this format")
        f.seek(info.header_offset)
        local = f.read(30)
        if local[:4] != b"PK\x03\x04":
            raise ValueError(f"member {info.filename}: no local header")
        n, m = struct.unpack("<HH", local[26:30])
        start = info.header_offset + 30 + n + m
        f.seek(start)
        version = np.lib.format.read_magic(f)
        if version not in ((1, 0), (2, 0)):
            raise ValueError(f"member {info.filename}: .npy version {version}")
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = read_header(f)
        if fortran or dtype.hasobject:
            raise ValueError(f"member {info.filename}: {'Fortran order' if fortran else 'objects'}")
        data = f.tell()
        if data - start + int(np.prod(shape)) * dtype.itemsize != info.file_size:
            raise ValueError(f"member {info.filename}: its size does not match its shape")
        out[name] = _Member(start, data, info.file_size, info.CRC, dtype, tuple(shape))
    return out


def _read_member(f, name: str, m: _Member) -> np.ndarray:
    """A member's array, read into memory once and checked against its CRC-32 (the zip's, as np.load checks)."""
    f.seek(m.offset)
    head = f.read(m.data - m.offset)
    a = np.empty(m.shape, m.dtype)
    raw = a.reshape(-1).view(np.uint8)
    if f.readinto(memoryview(raw)) != raw.size:
        raise ValueError(f"array {name!r} is cut short")
    if zlib.crc32(raw, zlib.crc32(head)) != m.crc:
        raise ValueError(f"array {name!r} does not match its checksum")
    return a


def open_entry(path: str | os.PathLike, key: str | None, version: int,
               validate: Callable[[Entry, dict], None] | None = None, deferred: tuple[str, ...] = ()
               ) -> Entry | None:
    """The cache entry at ``path``, or None when it is absent; an entry that does not open, has another version
    or key (None: any), fails a checksum or ``validate`` (which raises ValueError/KeyError) is discarded with a
    :class:`CacheWarning`, so that the caller recomputes it.

    Each member is read once, straight into its array (no copy through the zip reader), and its bytes are checked
    against the CRC-32 the header recorded (which the zip's directory must also have: an archive rewritten with
    other arrays fails too). ``deferred`` members are checked when they are first read (:meth:`Entry.stored`),
    not here: for large arrays that most readers never use."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        with open(path, "rb") as f, zipfile.ZipFile(f) as z:
            # the header first (small; the zip reader checks its CRC), so that an entry of another format says so
            header = json.loads(str(np.lib.format.read_array(io.BytesIO(z.read("__header__.npy")), allow_pickle=False)))
            if header.get("version") != version:
                raise ValueError(f"format version {header.get('version')}, expected {version}")
            if key is not None and header.get("key") != key:
                raise ValueError("written for another key")
            found, members = _members(f, z), {}
            for name, info in header["arrays"].items():
                if name not in found:
                    raise KeyError(f"array {name!r} is missing")
                m = found[name]
                if "crc" in info and m.crc != info["crc"]:
                    raise ValueError(f"array {name!r} does not match its checksum")
                if list(m.shape) != info["shape"]:
                    raise ValueError(f"array {name!r} has shape {list(m.shape)}, its header says {info['shape']}")
                members[name] = m
            read = {n: _read_member(f, n, m) for n, m in members.items() if n not in deferred}
            identity = _identity(f)
        entry = Entry(path, header, read, {n: m for n, m in members.items() if n in deferred}, identity)
        if validate is not None:
            validate(entry, header["meta"])
    except Exception as e:   # noqa: BLE001 -- whatever is wrong with an entry, it is recomputed, never trusted
        reason = f"{type(e).__name__}: {e}".splitlines()[0][:200]
        warnings.warn(f"discarding cache entry {path} ({reason}); recomputing it", CacheWarning, stacklevel=2)
        with contextlib.suppress(OSError):
            path.unlink()
        return None
    return entry


def load_entry(path: str | os.PathLike, key: str | None, version: int,
               validate: Callable[[Entry, dict], None] | None = None
               ) -> tuple[dict[str, np.ndarray], dict] | None:
    """(arrays, meta) of a cache entry, every array read, checked and in the dtype it was saved with; None as
    :func:`open_entry` says."""
    entry = open_entry(path, key, version, validate)
    return None if entry is None else ({n: entry[n] for n in entry}, entry.meta)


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
