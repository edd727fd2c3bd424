"""The FM store in Redis, so sweep workers on different machines share one cache.

Chosen with ``RSBENCH_FM_CACHE=redis://host:port/db`` (DESIGN.md section 6). It keeps exactly
what the diskcache store keeps, under the same cache keys: each entry as its canonical JSON
text (checksum included, checked on every read by the gateway), the hit/miss counters, and a
per-key lock so two workers asking the same new key make one live call between them. So
modes, damage detection and cassette export behave as with the local store, and a sweep run on
a cluster replays exactly like a local one.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from benchmark.floor.errors import RsbenchError
from benchmark.floor.fm.request import ENTRY_PREFIX, STAT_PREFIX, canonical_json

URL_SCHEMES = ("redis", "rediss", "unix")
NAMESPACE = "rsbench:fm:"
"""Prefix of every key this store writes, so a Redis database can hold other data too."""
LOCK_PREFIX = "lock:"
LOCK_TTL_MS = 30_000
"""A lock outlives its holder by at most this long (a worker killed mid-call)."""

# Deletes (or extends) the lock only while it still holds this holder's token, so a holder
# whose lock expired never releases the lock another worker took since (the Redis docs'
# single-instance lock pattern).
_RELEASE = "if redis.call('get', KEYS[1]) == ARGV[1] then return redis.call('del', KEYS[1]) " \
           "else return 0 end"
_EXTEND = "if redis.call('get', KEYS[1]) == ARGV[1] then " \
          "return redis.call('pexpire', KEYS[1], ARGV[2]) else return 0 end"


def is_store_url(spec: object) -> bool:
    """Returns whether ``spec`` names a Redis store (``redis://``, ``rediss://``, ``unix://``)."""
    return isinstance(spec, str) and spec.split("://", 1)[0] in URL_SCHEMES and "://" in spec


def redact(url: str) -> str:
    """Returns the URL without its password (for messages and manifests)."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    netloc = f"{parts.username or ''}:***@{parts.hostname}"
    if parts.port:
        netloc += f":{parts.port}"
    return urlunsplit(parts._replace(netloc=netloc))


class RedisStore:
    """The shared, writable store: one Redis database, the same interface as ``DiskStore``.

    Args:
        url: ``redis://[:password@]host:port/db`` (``rediss://`` for TLS, ``unix://`` for a
            socket).
        namespace: prefix of every key written.

    Raises:
        RsbenchError: the redis client is not installed or the server does not answer.
    """

    def __init__(self, url: str, namespace: str = NAMESPACE) -> None:
        try:
            import redis
        except ImportError:
            raise RsbenchError(
                f"RSBENCH_FM_CACHE={redact(url)} needs the redis client: "
                "pip install 'rsbench[ray]' (or `make setup-ray`), or pip install redis"
            ) from None
        self.url = url
        self.path = redact(url)  # what messages name, as DiskStore.path
        self.namespace = namespace
        self._client = redis.Redis.from_url(url, decode_responses=True,
                                            socket_connect_timeout=5, health_check_interval=30)
        try:
            self._client.ping()
        except redis.exceptions.RedisError as exc:
            raise RsbenchError(
                f"cannot reach the FM cache at {self.path} ({str(exc).rstrip('.')}); start "
                "redis-server there, or point RSBENCH_FM_CACHE (or --cache) at a folder"
            ) from None
        self._release = self._client.register_script(_RELEASE)
        self._extend = self._client.register_script(_EXTEND)

    def _entry(self, key: str) -> str:
        return f"{self.namespace}{ENTRY_PREFIX}{key}"

    def get_raw(self, key: str) -> str | None:
        """Returns the stored JSON text of ``key``, or None."""
        value = self._client.get(self._entry(key))
        return value.decode() if isinstance(value, bytes) else value

    def put(self, entry: dict[str, Any]) -> None:
        """Stores (or overwrites) an entry."""
        self._client.set(self._entry(entry["key"]), canonical_json(entry))

    def put_raw(self, key: str, text: str) -> None:
        """Stores an entry's JSON text as it is (for tests of damage detection and imports)."""
        self._client.set(self._entry(key), text)

    def delete(self, key: str) -> None:
        """Removes an entry."""
        self._client.delete(self._entry(key))

    def iter_keys(self) -> Iterator[str]:
        """Yields every entry key once."""
        prefix = self._entry("")
        seen: set[str] = set()
        # SCAN may return a key more than once while the keyspace changes; hence ``seen``.
        for name in self._client.scan_iter(match=prefix + "*", count=1000):
            key = name[len(prefix):]
            if key not in seen:
                seen.add(key)
                yield key

    def incr(self, name: str, amount: int = 1) -> None:
        """Adds to a persistent counter (INCRBY is atomic across workers)."""
        self._client.incrby(f"{self.namespace}{STAT_PREFIX}{name}", amount)

    def counter(self, name: str) -> int:
        """Returns a persistent counter."""
        return int(self._client.get(f"{self.namespace}{STAT_PREFIX}{name}") or 0)

    @contextmanager
    def single_flight(self, key: str) -> Iterator[None]:
        """Holds a lock on ``key`` across workers and machines while its answer is fetched.

        The lock is ``SET NX PX`` with a random token; a thread renews its expiry while it is
        held, so a slow live call keeps it and a killed holder frees it after LOCK_TTL_MS.
        """
        name = f"{self.namespace}{LOCK_PREFIX}{key}"
        token = secrets.token_hex(16)
        wait_s = 0.01
        while not self._client.set(name, token, nx=True, px=LOCK_TTL_MS):
            time.sleep(wait_s)
            wait_s = min(wait_s * 2, 0.2)
        stop = threading.Event()
        renew = threading.Thread(target=self._keep_lock, args=(name, token, stop), daemon=True)
        renew.start()
        try:
            yield
        finally:
            stop.set()
            renew.join()
            self._release(keys=[name], args=[token])

    def _keep_lock(self, name: str, token: str, stop: threading.Event) -> None:
        while not stop.wait(LOCK_TTL_MS / 3000):
            self._extend(keys=[name], args=[token, LOCK_TTL_MS])

    def close(self) -> None:
        self._client.close()
