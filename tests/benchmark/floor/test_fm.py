"""The FM gateway against a real OpenAI-compatible server on 127.0.0.1 (tests/fm_server.py)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fm_server import FakeOpenAI
from waiting import finish, wait_for

from benchmark.floor.fm import (
    FMBudgetExceeded,
    FMConfig,
    FMDamagedEntry,
    FMGateway,
    FMProviderError,
    FMReplayMiss,
)
from benchmark.floor.fm.cassettes import export, import_cassette, verify
from benchmark.floor.fm.request import Frame
from benchmark.floor.fm.store import DiskStore

MSG = [{"role": "user", "content": "Write a reward for reaching the goal."}]


def _gateway(tmp_path: Path, server: FakeOpenAI, mode: str = "auto", **cfg) -> FMGateway:
    config = FMConfig(coder_model="openai/tiny", critic_model="openai/tiny-vision",
                      api_base=server.base_url, backoff_s=0.01, timeout_s=60, **cfg)
    return FMGateway(config, mode, store=tmp_path / "cache", cassettes=tmp_path / "cassettes")


def test_live_call_then_hit_then_replay_without_server(tmp_path, server):
    first = _gateway(tmp_path, server).complete("coder", MSG)
    assert not first.cached and first.text == server.answer
    assert first.model == "served-tiny" and first.usage["total_tokens"] == 18
    again = _gateway(tmp_path, server).complete("coder", MSG)
    assert again.cached and again.text == first.text and again.key == first.key
    assert len(server.requests) == 1  # the second identical call never reached the server
    server.stop()
    replayed = _gateway(tmp_path, server, "replay").complete("coder", MSG)
    assert replayed.cached and replayed.text == first.text
    assert replayed.latency_s == first.latency_s  # the original call's latency is kept


def test_record_overwrites(tmp_path, server):
    _gateway(tmp_path, server).complete("coder", MSG)
    server.answer = "a newer answer"
    recorded = _gateway(tmp_path, server, "record").complete("coder", MSG)
    assert recorded.text == "a newer answer" and len(server.requests) == 2
    assert _gateway(tmp_path, server).complete("coder", MSG).text == "a newer answer"


def test_image_arrives_as_png_data_url_and_is_keyed_by_hash(tmp_path, server):
    frame = np.zeros((8, 8, 3), dtype=np.uint8)
    gw = _gateway(tmp_path, server)
    a = gw.complete("critic", MSG, images=[frame])
    parts = server.requests[0]["messages"][0]["content"]
    assert parts[0] == {"type": "text", "text": MSG[0]["content"]}
    assert parts[1]["image_url"]["url"].startswith("data:image/png;base64,")
    frame[0, 0] = 255
    b = gw.complete("critic", MSG, images=[frame])
    assert a.key != b.key and len(server.requests) == 2
    with pytest.raises(FMReplayMiss, match="image 0: recorded sha256"):
        frame[1, 1] = 7
        _gateway(tmp_path, server, "replay").complete("critic", MSG, images=[frame])


def test_a_frame_keyed_by_its_source_asks_the_same_request_whatever_its_pixels(tmp_path,
                                                                              server):
    calls = []
    gw = _gateway(tmp_path, server)
    gw.on_call = calls.append
    pixels = np.zeros((8, 8, 3), dtype=np.uint8)
    a = gw.complete("critic", MSG, images=[Frame(pixels, "ab" * 32)])
    drawn_otherwise = pixels.copy()
    drawn_otherwise[3, 3] = 1  # a renderer on another CPU rounds one pixel the other way
    b = _gateway(tmp_path, server, "replay").complete(
        "critic", MSG, images=[Frame(drawn_otherwise, "ab" * 32)])
    assert b.cached and b.key == a.key and len(server.requests) == 1
    assert server.requests[0]["messages"][0]["content"][1]["image_url"]["url"].startswith(
        "data:image/png;base64,")  # the model still receives the pixels
    assert calls[0]["images"] == ["ab" * 8]
    with pytest.raises(FMReplayMiss, match="image 0: recorded source abababababab, asked "
                                           "source cdcdcdcdcdcd"):
        _gateway(tmp_path, server, "replay").complete("critic", MSG,
                                                      images=[Frame(pixels, "cd" * 32)])


def test_rate_limit_is_retried(tmp_path, server):
    server.script = [429, "ok"]
    answer = _gateway(tmp_path, server).complete("coder", MSG)
    assert answer.text == server.answer and len(server.requests) == 2


def test_rate_limit_retries_are_bounded(tmp_path, server):
    server.script = [429] * 10
    with pytest.raises(FMProviderError, match="status 429: gave up after 3 tries"):
        _gateway(tmp_path, server, retries=2).complete("coder", MSG)
    assert len(server.requests) == 3


def test_server_error_gives_one_clear_error(tmp_path, server):
    server.script = [500]
    with pytest.raises(FMProviderError) as err:
        _gateway(tmp_path, server).complete("coder", MSG)
    assert "provider 'openai', model 'openai/tiny', status 500" in str(err.value)
    assert err.value.status == 500 and len(server.requests) == 1


@pytest.mark.parametrize("failure", ["malformed", "html"])
def test_a_200_that_is_not_json_says_so(tmp_path, server, failure):
    server.script = [failure]
    with pytest.raises(FMProviderError) as err:
        _gateway(tmp_path, server).complete("coder", MSG)
    assert err.value.status == 200 and "status 500" not in str(err.value)
    assert f"the server at {server.base_url} answered 200 with a body that is not JSON" in str(
        err.value)
    assert len(server.requests) == 1  # not retried: the same server would answer the same


def test_budget_stops_spending(tmp_path, server):
    gw = _gateway(tmp_path, server, max_calls=1)
    gw.complete("coder", MSG)
    gw.complete("coder", MSG)  # a hit costs nothing
    with pytest.raises(FMBudgetExceeded, match="max_calls=1"):
        gw.complete("coder", [{"role": "user", "content": "another prompt"}])
    assert len(server.requests) == 1


def test_replay_miss_names_the_nearest_request_and_the_difference(tmp_path, server):
    _gateway(tmp_path, server).complete("coder", MSG)
    changed = [{"role": "user", "content": "Write a reward for reaching the red goal."}]
    with pytest.raises(FMReplayMiss) as err:
        _gateway(tmp_path, server, "replay").complete("coder", changed)
    msg = str(err.value)
    assert "message 0 (user) text differs" in msg and "+Write a reward for reaching the red" in msg
    with pytest.raises(FMReplayMiss, match="param temperature: recorded 0.0, asked 0.5"):
        _gateway(tmp_path, server, "replay", temperature=0.5).complete("coder", MSG)


def test_damaged_entry_is_reported_and_never_used(tmp_path, server):
    first = _gateway(tmp_path, server).complete("coder", MSG)
    store = DiskStore(tmp_path / "cache")
    entry = json.loads(store.get_raw(first.key))
    entry["response"]["text"] = "tampered"
    store.put_raw(first.key, json.dumps(entry))
    with pytest.raises(FMDamagedEntry, match="checksum mismatch"):
        _gateway(tmp_path, server, "replay").complete("coder", MSG)
    with pytest.warns(UserWarning, match="damaged cache entry"):
        fixed = _gateway(tmp_path, server).complete("coder", MSG)
    assert fixed.text == server.answer and not fixed.cached and len(server.requests) == 2
    assert verify(store, None)[1] == []


def test_cassette_round_trip_is_byte_identical_and_serves_replay(tmp_path, server):
    gw = _gateway(tmp_path, server)
    for i in range(5):
        gw.complete("coder", [{"role": "user", "content": f"prompt {i}"}], meta={"task": "reach"})
    store = DiskStore(tmp_path / "cache")
    first = tmp_path / "one.jsonl"
    assert export(store, first) == 5
    fresh = DiskStore(tmp_path / "fresh")
    assert import_cassette(fresh, first) == (5, [])
    second = tmp_path / "two.jsonl"
    export(fresh, second)
    assert first.read_bytes() == second.read_bytes()
    keys = [json.loads(line)["key"] for line in first.read_text().splitlines()]
    assert keys == sorted(keys)
    # A cassette folder is a read-only layer: an empty local store replays from it.
    (tmp_path / "cassettes").mkdir()
    first.rename(tmp_path / "cassettes" / "reach.jsonl")
    server.stop()
    replay = FMGateway(gw.cfg, "replay", store=tmp_path / "empty",
                       cassettes=tmp_path / "cassettes")
    assert replay.complete("coder", [{"role": "user", "content": "prompt 3"}]).cached


HAMMER = textwrap.dedent("""
    import json, os, sys, time
    from benchmark.floor.fm import FMConfig, FMGateway
    from benchmark.floor.fm.backends import _litellm
    _litellm()  # seconds, many more on a loaded machine: before the barrier, not under a lock
    open(sys.argv[4], "w").close()  # ready
    while not os.path.exists(sys.argv[3]):  # start together, so the callers collide
        time.sleep(0.01)
    cfg = FMConfig(coder_model="openai/tiny", api_base=sys.argv[2], timeout_s=60)
    gw = FMGateway(cfg, "auto", store=sys.argv[1], cassettes=sys.argv[1] + "-none")
    texts = [gw.complete("coder", [{"role": "user", "content": f"p{i}"}]).key
             for i in range(12)]
    print(json.dumps(texts))
""")


def run_hammers(store: str, server: FakeOpenAI, folder: Path, n: int = 4) -> list[str]:
    """Runs ``n`` HAMMER processes on ``store`` and returns what each printed. Each marks
    itself ready (litellm imported: seconds apiece, more on a loaded machine); only when all
    are ready are they let go, at once, so that their calls collide."""
    go, ready = folder / "go", [folder / f"ready{i}" for i in range(n)]
    procs = [subprocess.Popen([sys.executable, "-c", HAMMER, store, server.base_url, str(go),
                               str(mark)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for mark in ready]
    try:
        wait_for(lambda: all(mark.exists() for mark in ready),
                 f"{n} hammer processes to import litellm", alive=procs)
        go.touch()
        outs = [finish(proc, f"hammer process {i} (12 calls)") for i, proc in enumerate(procs)]
    finally:  # a failed wait leaves none of them waiting at the barrier
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert all(p.returncode == 0 for p in procs), [o[1][-500:] for o in outs]
    return [o[0] for o in outs]


@pytest.mark.slow
def test_many_processes_share_one_cache_with_one_live_call_per_key(tmp_path, server):
    cache = str(tmp_path / "shared")
    server.delay_s = 0.05
    keys = [json.loads(out) for out in run_hammers(cache, server, tmp_path)]
    assert all(k == keys[0] for k in keys)
    assert len(server.requests) == 12  # single flight: each new key called once in all
    checked, problems = verify(DiskStore(cache), None)
    assert checked == 12 and problems == []


def test_standins_answer_offline_and_replay_identically(tmp_path):
    gw = FMGateway(FMConfig(), "auto", store=tmp_path / "c", cassettes=tmp_path / "none")
    ctx = {"task": "reach", "stage": "initial", "version": 1}
    first = gw.complete("coder", MSG, context=ctx)
    assert first.model == "surrogate/coder" and "```python" in first.text
    again = FMGateway(FMConfig(), "replay", store=tmp_path / "c", cassettes=tmp_path / "none")
    assert again.complete("coder", MSG, context=ctx).text == first.text
    with pytest.raises(FMReplayMiss, match="context hash"):
        again.complete("coder", MSG, context={**ctx, "version": 2})


def test_a_template_change_changes_the_key(tmp_path, monkeypatch):
    import shutil

    from benchmark.floor.fm import prompts
    from envs import get_task

    task = get_task("reach")
    gw = FMGateway(FMConfig(), "auto", store=tmp_path / "c", cassettes=tmp_path / "none")
    ctx = {"task": "reach", "stage": "initial", "version": 1}
    before = gw.complete("coder", prompts.render(task, "initial"), context=ctx).key
    copy = tmp_path / "prompts"
    shutil.copytree(prompts.PROMPT_DIR, copy)
    path = copy / "reach" / "initial.md"
    path.write_text(path.read_text().replace("Start simple", "Begin simply"))
    monkeypatch.setattr(prompts, "PROMPT_DIR", copy)
    after = gw.complete("coder", prompts.render(task, "initial"), context=ctx)
    assert after.key != before and not after.cached


def test_every_task_has_every_prompt_stage():
    from benchmark.floor.fm.prompts import STAGES, template_path
    from envs import TASKS

    for name in TASKS:
        for stage in STAGES:
            assert template_path(name, stage).is_file()


def _without_provider_keys(monkeypatch) -> None:
    """Removes every provider key variable (OPENAI_API_KEY, GROQ_API_KEY, ...)."""
    import os

    for name in list(os.environ):
        if name.endswith(("_API_KEY", "_KEY_ID", "_ADMIN_KEY")):
            monkeypatch.delenv(name)


def test_a_local_server_without_a_key_is_sent_the_placeholder(tmp_path, server, monkeypatch):
    from benchmark.floor.fm.backends import PLACEHOLDER_API_KEY

    _without_provider_keys(monkeypatch)
    answer = _gateway(tmp_path, server).complete("coder", MSG)
    assert answer.text == server.answer and not answer.cached
    assert server.authorizations == [f"Bearer {PLACEHOLDER_API_KEY}"]


def test_a_set_provider_key_is_sent_to_the_local_server_instead(tmp_path, server):
    _gateway(tmp_path, server).complete("coder", MSG)
    assert server.authorizations == ["Bearer test-key"]  # the fixture's OPENAI_API_KEY


def test_a_local_server_that_wants_a_key_says_to_set_one(tmp_path, server, monkeypatch):
    _without_provider_keys(monkeypatch)
    server.script = [401]
    with pytest.raises(FMProviderError, match="wants an API key, and none is set") as err:
        _gateway(tmp_path, server).complete("coder", MSG)
    assert err.value.status == 401 and "OPENAI_API_KEY" in str(err.value)


def test_without_api_base_a_missing_key_is_still_reported(monkeypatch):
    from benchmark.floor.fm.backends import call_litellm

    _without_provider_keys(monkeypatch)
    cfg = FMConfig(coder_model="openai/tiny", retries=0, timeout_s=5)
    # No placeholder: litellm refuses before any request (with one, it would try api.openai.com).
    with pytest.raises(FMProviderError, match="Missing credentials.*OPENAI_API_KEY"):
        call_litellm("openai/tiny", MSG, cfg)
