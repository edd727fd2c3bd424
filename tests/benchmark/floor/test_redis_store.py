"""The Redis FM store against a real redis-server on 127.0.0.1 (started by these tests)."""

from __future__ import annotations

import importlib.util
import json
import shutil
import threading
import time

import pytest
from services import free_port, redis_server, require
from test_fm import MSG, run_hammers
from waiting import HANG_GUARD_S

from benchmark.floor.errors import RsbenchError
from benchmark.floor.fm import FMConfig, FMDamagedEntry, FMGateway
from benchmark.floor.fm.cassettes import export, import_cassette, stats, verify
from benchmark.floor.fm.redis_store import LOCK_PREFIX, NAMESPACE, RedisStore, redact
from benchmark.floor.fm.request import cache_key, key_request
from benchmark.floor.fm.store import DiskStore, make_entry, open_store

require(importlib.util.find_spec("redis") is not None, "the redis client (make setup-ray)")
require(shutil.which("redis-server") is not None, "redis-server (Debian package redis-server)")
redis = pytest.importorskip("redis")


# Its module-scoped fixtures are built once: under --dist loadgroup the module runs in one worker.
pytestmark = pytest.mark.xdist_group("redis_store")


@pytest.fixture(scope="module")
def redis_base():
    with redis_server() as url:
        yield url


@pytest.fixture
def redis_url(redis_base):
    """An empty database of the test server."""
    url = f"{redis_base}/0"
    redis.Redis.from_url(url).flushdb()
    return url


def _entries(n: int) -> list[dict]:
    out = []
    for i in range(n):
        request = key_request("openai/tiny", [{"role": "user", "content": f"prompt {i}"}],
                              {"temperature": 0.0, "max_tokens": 64}, 0, None, [])
        response = {"text": f"answer {i}", "model": "served-tiny", "usage": {"total_tokens": 3},
                    "latency_s": 0.01 * i, "cost_usd": None}
        out.append(make_entry(cache_key(request), request, response, {"task": "reach"}))
    return out


def test_open_store_takes_a_url_a_folder_or_the_variable(tmp_path, redis_url, monkeypatch):
    assert isinstance(open_store(redis_url), RedisStore)
    assert isinstance(open_store(tmp_path / "c"), DiskStore)
    monkeypatch.setenv("RSBENCH_FM_CACHE", redis_url)
    assert isinstance(open_store(), RedisStore)
    assert isinstance(FMGateway(store=None).store, RedisStore)
    assert redact("redis://:secret@127.0.0.1:6379/0") == "redis://:***@127.0.0.1:6379/0"
    with pytest.raises(RsbenchError, match="cannot reach the FM cache at redis://127.0.0.1"):
        RedisStore(f"redis://127.0.0.1:{free_port()}/0")


def test_disk_and_redis_holding_the_same_entries_export_the_same_cassette(tmp_path, redis_url):
    disk, shared = DiskStore(tmp_path / "disk"), RedisStore(redis_url)
    for entry in _entries(5):
        disk.put(entry)
        shared.put(entry)
    assert sorted(shared.iter_keys()) == sorted(disk.iter_keys())
    assert export(disk, tmp_path / "disk.jsonl") == export(shared, tmp_path / "redis.jsonl") == 5
    assert (tmp_path / "disk.jsonl").read_bytes() == (tmp_path / "redis.jsonl").read_bytes()
    # A cassette imported into Redis exports byte-identically again.
    redis.Redis.from_url(redis_url).flushdb()
    assert import_cassette(shared, tmp_path / "disk.jsonl") == (5, [])
    export(shared, tmp_path / "again.jsonl")
    assert (tmp_path / "again.jsonl").read_bytes() == (tmp_path / "disk.jsonl").read_bytes()
    shared.incr("hits", 2)
    assert stats(shared, None)["hits"] == 2 and stats(shared, None)["entries"] == 5
    shared.delete(next(iter(shared.iter_keys())))
    assert len(list(shared.iter_keys())) == 4


def test_gateway_on_redis_hits_replays_and_rejects_a_damaged_entry(tmp_path, redis_url, server):
    cfg = FMConfig(coder_model="openai/tiny", api_base=server.base_url, backoff_s=0.01,
                   timeout_s=5)
    first = FMGateway(cfg, "auto", store=redis_url, cassettes=tmp_path / "none").complete(
        "coder", MSG)
    again = FMGateway(cfg, "auto", store=redis_url, cassettes=tmp_path / "none").complete(
        "coder", MSG)
    assert not first.cached and again.cached and len(server.requests) == 1
    server.stop()
    replay = FMGateway(cfg, "replay", store=redis_url, cassettes=tmp_path / "none")
    assert replay.complete("coder", MSG).text == first.text
    store = RedisStore(redis_url)
    entry = json.loads(store.get_raw(first.key))
    entry["response"]["text"] = "tampered"
    store.put_raw(first.key, json.dumps(entry))
    with pytest.raises(FMDamagedEntry, match="checksum mismatch"):
        replay.complete("coder", MSG)
    assert len(verify(store, None)[1]) == 1
    assert store.counter("hits") == 2 and store.counter("misses") == 1


@pytest.mark.slow
def test_processes_share_redis_with_one_live_call_per_key(redis_url, server, tmp_path):
    server.delay_s = 0.05
    run_hammers(redis_url, server, tmp_path)
    assert len(server.requests) == 12  # single flight through Redis: each key called once
    checked, problems = verify(RedisStore(redis_url), None)
    assert checked == 12 and problems == []


def test_single_flight_excludes_frees_on_error_and_outlives_a_dead_holder(redis_url):
    store = RedisStore(redis_url)
    client = redis.Redis.from_url(redis_url)
    lock = f"{NAMESPACE}{LOCK_PREFIX}k"
    order = []

    def second() -> None:
        with store.single_flight("k"):
            order.append("second")

    with store.single_flight("k"):
        other = threading.Thread(target=second)
        other.start()
        time.sleep(0.3)  # a chance to take the lock, if it could; late is as good
        order.append("first")  # the other holder is still waiting
    other.join(HANG_GUARD_S)
    assert not other.is_alive(), f"the second holder still waits after {HANG_GUARD_S} s: a hang"
    assert order == ["first", "second"]
    with pytest.raises(ValueError), store.single_flight("k"):
        raise ValueError("the live call failed")
    assert not client.exists(lock)
    start = time.monotonic()  # before the lock is set, so a slow step cannot shorten the wait
    client.set(lock, "a worker that died", px=300)  # its lock expires; nobody waits forever
    with store.single_flight("k"):
        assert client.get(lock) != b"a worker that died"
        waited = time.monotonic() - start
    assert waited >= 0.25, waited  # the dead holder's lock was kept until it expired (300 ms)
