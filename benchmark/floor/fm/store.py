"""Where FM answers are kept: a local diskcache store and read-only cassette layers.

An entry is a JSON object ``{key, request, response, meta, created, checksum}``; the checksum
is the SHA-256 of the canonical JSON of the entry without it, so a damaged entry (bit rot, a
hand edit, a truncated line) is detected and never used. Cassettes under
``results/cassettes/`` (``*.jsonl``, or ``*.jsonl.gz`` gzip-compressed) hold one entry a
line, sorted by key, and are consulted after the local store so a fresh clone replays
committed runs with no import step.

``RSBENCH_FM_CACHE`` is a folder for the diskcache store, or a ``redis://host:port/db`` URL for
the shared Redis store (``benchmark/floor/fm/redis_store.py``); ``open_store`` picks between them.
"""

from __future__ import annotations

import fcntl
import gzip
import json
import os
import sqlite3
import time
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

from benchmark.floor.errors import path_problem
from benchmark.floor.fm.errors import FMDamagedEntry, FMStoreError
from benchmark.floor.fm.redis_store import RedisStore, is_store_url
from benchmark.floor.fm.request import (
    ENTRY_PREFIX,
    STAT_PREFIX,
    cache_key,
    canonical_json,
    sha256_hex,
)

REPO_ROOT = Path(__file__).resolve().parents[3]
CACHE_ENV = "RSBENCH_FM_CACHE"
_cache_env = os.environ.get(CACHE_ENV, "")
# A redis:// value is not a folder: the diskcache default then stays .rsbench/fm-cache.
DEFAULT_CACHE = Path(_cache_env if _cache_env and "://" not in _cache_env
                     else ".rsbench/fm-cache")
DEFAULT_CASSETTES = Path(os.environ.get("RSBENCH_CASSETTES", REPO_ROOT / "results" / "cassettes"))


def make_entry(key: str, request: dict, response: dict, meta: dict) -> dict[str, Any]:
    """Returns a new entry with its checksum."""
    entry = {"key": key, "request": request, "response": response, "meta": meta,
             "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    entry["checksum"] = entry_checksum(entry)
    return entry


def entry_checksum(entry: dict[str, Any]) -> str:
    """Returns the checksum of an entry's content (everything but the checksum)."""
    return sha256_hex(canonical_json({k: v for k, v in entry.items() if k != "checksum"}))


def check_entry(entry: dict[str, Any], where: str) -> dict[str, Any]:
    """Returns the entry if its checksum and key match its content, else raises."""
    if entry.get("checksum") != entry_checksum(entry):
        raise FMDamagedEntry(f"damaged cache entry {entry.get('key', '?')[:16]} in {where}: "
                             "checksum mismatch; it will not be used (re-record it or delete it)")
    if entry.get("key") != cache_key(entry.get("request", {})):
        raise FMDamagedEntry(f"cache entry {entry['key'][:16]} in {where}: its key is not the "
                             "hash of its request; it will not be used")
    return entry


def parse_line(line: str, where: str) -> dict[str, Any]:
    """Parses one stored entry, raising FMDamagedEntry when it is not valid JSON."""
    try:
        entry = json.loads(line)
    except json.JSONDecodeError as exc:
        raise FMDamagedEntry(f"damaged cache entry in {where}: not JSON ({exc})") from None
    if not isinstance(entry, dict):
        raise FMDamagedEntry(f"damaged cache entry in {where}: not a JSON object")
    return entry


class DiskStore:
    """The local, writable store: diskcache (SQLite) under a git-ignored folder.

    diskcache is safe for concurrent processes; ``single_flight`` adds a per-key file lock
    so two workers asking the same new key make one live call between them. SQLite errors
    (a damaged ``cache.db``, one that cannot be opened) become ``FMStoreError`` naming the
    folder and the fix, on open and on every use.

    Raises:
        FolderError: the folder cannot be made or used (a regular file, no permission).
        FMStoreError: SQLite cannot open or read the store.
    """

    def __init__(self, path: Path | str | None = None) -> None:
        import diskcache

        self.path = Path(path or DEFAULT_CACHE)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            with self._sqlite():
                self._cache = diskcache.Cache(str(self.path))
        except OSError as exc:
            raise path_problem(exc, "FM cache folder") from None

    @contextmanager
    def _sqlite(self) -> Iterator[None]:
        """Turns a SQLite error into an FMStoreError that names the folder and the fix."""
        try:
            yield
        except sqlite3.OperationalError as exc:  # locked past the timeout, cannot open, ...
            raise FMStoreError(
                f"cannot use the FM cache {self.path}: SQLite says '{exc}'; check that the "
                "folder can be read and written, or point --cache / RSBENCH_FM_CACHE at "
                "another folder") from None
        except sqlite3.DatabaseError as exc:  # "database disk image is malformed", ...
            db = self.path / "cache.db"
            raise FMStoreError(
                f"the FM cache {self.path} is damaged: SQLite cannot read {db} ({exc}). Move "
                f"the folder aside (mv {self.path} {self.path}.damaged) or delete it; the "
                "answers it held are asked again (or replayed from cassettes), and committed "
                "cassettes (results/cassettes) are not affected") from None

    def get_raw(self, key: str) -> str | None:
        """Returns the stored JSON text of ``key``, or None."""
        with self._sqlite():
            return self._cache.get(ENTRY_PREFIX + key)

    def put(self, entry: dict[str, Any]) -> None:
        """Stores (or overwrites) an entry."""
        with self._sqlite():
            self._cache.set(ENTRY_PREFIX + entry["key"], canonical_json(entry))

    def put_raw(self, key: str, text: str) -> None:
        """Stores an entry's JSON text as it is (for tests of damage detection and imports)."""
        with self._sqlite():
            self._cache.set(ENTRY_PREFIX + key, text)

    def delete(self, key: str) -> None:
        """Removes an entry."""
        with self._sqlite():
            self._cache.delete(ENTRY_PREFIX + key)

    def iter_keys(self) -> Iterator[str]:
        """Yields every entry key."""
        with self._sqlite():
            for k in self._cache.iterkeys():
                if isinstance(k, str) and k.startswith(ENTRY_PREFIX):
                    yield k[len(ENTRY_PREFIX):]

    def incr(self, name: str, amount: int = 1) -> None:
        """Adds to a persistent counter (atomic across processes)."""
        with self._sqlite():
            self._cache.incr(STAT_PREFIX + name, amount, default=0)

    def counter(self, name: str) -> int:
        """Returns a persistent counter."""
        with self._sqlite():
            return int(self._cache.get(STAT_PREFIX + name, 0))

    @contextmanager
    def single_flight(self, key: str) -> Iterator[None]:
        """Holds an exclusive lock on ``key`` across processes while its answer is fetched."""
        lock_dir = self.path / "locks"
        try:
            lock_dir.mkdir(exist_ok=True)
            fd = os.open(lock_dir / f"{key}.lock", os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise path_problem(exc, "FM cache lock") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def close(self) -> None:
        self._cache.close()


Store = Union[DiskStore, "RedisStore"]
"""A writable store: both kinds have get_raw, put, put_raw, delete, iter_keys, incr, counter,
single_flight, close and a ``path`` that names them in messages."""


def open_store(spec: Store | Path | str | None = None) -> Store:
    """Opens the store ``spec`` names: a store as it is, a redis:// URL, or a folder.

    None means ``RSBENCH_FM_CACHE`` read now (so a sweep worker sees the value its driver
    passed), falling back to the diskcache folder ``DEFAULT_CACHE``.
    """
    if isinstance(spec, (DiskStore, RedisStore)):
        return spec
    if spec is None and is_store_url(os.environ.get(CACHE_ENV)):
        spec = os.environ[CACHE_ENV]
    if is_store_url(spec):
        return RedisStore(str(spec))
    return DiskStore(spec)


@dataclass(frozen=True)
class _Parsed:
    """The lines of a cassette folder: every one in order, the first of each key, and where
    the lines that are not JSON objects are (their key is unknown, so they never match)."""

    lines: list[tuple[str, str, str]]
    """(key, JSON text, "file:line") of every non-blank line, in file and line order."""
    copies: dict[str, list[tuple[str, str]]]
    """key -> every (JSON text, "file:line") of that key, first first."""
    unreadable: list[str]
    """"file:line" of each line that is not a JSON object."""


# Parsed cassette folders, keyed by the folder and its files' names, sizes and mtimes: a
# process that opens many gateways (a test session, a sweep driver) reads each folder once.
_PARSED: dict[tuple, _Parsed] = {}


CASSETTE_SUFFIXES = (".jsonl", ".jsonl.gz")
"""A cassette's name ends in one of these: plain JSON lines, or the same gzip-compressed
(the large cassettes of model-in-the-loop methods, whose JSON repeats its prompts)."""


def cassette_paths(folder: Path) -> list[Path]:
    """Returns the cassettes of ``folder`` in name order (none if it is not a folder)."""
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.name.endswith(CASSETTE_SUFFIXES))


def read_cassette(path: Path) -> tuple[str, bool]:
    """Returns a cassette's text and whether all of it could be read.

    In a plain cassette a damaged byte spoils only its line (that entry then fails its
    checksum). A damaged gzip stream cannot be read past the damage: the lines before it are
    kept, and the False says the rest was lost (the caller reports where).
    """
    path = Path(path)
    if not path.name.endswith(".gz"):
        return path.read_text(encoding="utf-8", errors="replace"), True
    # Decompressed a chunk at a time, so that what precedes a damaged or cut-off part is kept.
    inflate, out, whole = zlib.decompressobj(wbits=31), bytearray(), True
    with path.open("rb") as f:
        try:
            while chunk := f.read(1 << 16):
                out += inflate.decompress(chunk)
            whole = inflate.eof and not inflate.unused_data
        except zlib.error:
            whole = False
    text = out.decode("utf-8", errors="replace")
    if not whole:  # the last line may be cut off: it is not kept either
        text = text[:text.rfind("\n") + 1]
    return text, whole


def damaged_stream(path: Path, line: int) -> str:
    """Where a damaged gzip stream's unread part begins, as every report names it."""
    return f"{path}:{line} onwards (a damaged gzip stream)"


def cassette_bytes(text: str, path: Path) -> bytes:
    """Encodes a cassette's text for ``path``: gzip-compressed (mtime 0, so the same
    entries always give the same bytes) where its name ends in ``.gz``."""
    data = text.encode("utf-8")
    return gzip.compress(data, compresslevel=9, mtime=0) if path.name.endswith(".gz") else data


def _parse_cassettes(paths: list[Path]) -> _Parsed:
    """Reads every line of the cassettes, keyed by the key each line says it has."""
    lines: list[tuple[str, str, str]] = []
    copies: dict[str, list[tuple[str, str]]] = {}
    unreadable: list[str] = []
    for path in paths:
        text, whole = read_cassette(path)
        n = 0
        for n, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            where = f"{path}:{n}"
            try:
                key = str(json.loads(line).get("key", f"?{where}"))
            except (json.JSONDecodeError, AttributeError):
                key = f"?{where}"  # never matches a real key; verify reports it
                unreadable.append(where)
            lines.append((key, line, where))
            copies.setdefault(key, []).append((line, where))
        if not whole:
            unreadable.append(damaged_stream(path, n + 1))
    return _Parsed(lines, copies, unreadable)


class CassetteLayer:
    """Read-only entries from the ``*.jsonl`` and ``*.jsonl.gz`` cassettes of a folder,
    loaded once per process."""

    def __init__(self, folder: Path | str | None = None) -> None:
        self.folder = Path(folder or DEFAULT_CASSETTES)
        self._parsed: _Parsed | None = None

    def _load(self) -> _Parsed:
        if self._parsed is None:
            paths = cassette_paths(self.folder)
            try:
                stamp = (str(self.folder.resolve()),
                         tuple((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in paths))
                if stamp not in _PARSED:
                    _PARSED[stamp] = _parse_cassettes(paths)
            except OSError as exc:
                raise path_problem(exc, "cassette") from None
            self._parsed = _PARSED[stamp]
        return self._parsed

    def get_raw(self, key: str) -> tuple[str, str] | None:
        """Returns (JSON text, "file:line") of the first line of ``key``, or None."""
        copies = self._load().copies.get(key)
        return copies[0] if copies else None

    def get_all(self, key: str) -> list[tuple[str, str]]:
        """Returns (JSON text, "file:line") of every line of ``key``, first first."""
        return list(self._load().copies.get(key, ()))

    def items(self) -> Iterator[tuple[str, str, str]]:
        """Yields (key, JSON text, where) for every cassette line, duplicates included."""
        yield from self._load().lines

    def unreadable(self) -> list[str]:
        """Returns "file:line" of each cassette line that is not a JSON object."""
        return list(self._load().unreadable)

