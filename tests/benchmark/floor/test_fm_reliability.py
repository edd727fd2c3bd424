"""The gateway's floor when things go wrong: cut-off answers, hanging or wrong servers,
unreadable cassette lines, keys recorded twice, and a damaged SQLite store."""

from __future__ import annotations

import gzip
import json
import warnings
from pathlib import Path

import pytest
from fm_server import FakeOpenAI

from benchmark.floor.errors import FolderError
from benchmark.floor.fm import FMConfig, FMDamagedEntry, FMGateway, FMProviderError, FMReplayMiss
from benchmark.floor.fm.cassettes import export, import_cassette, verify
from benchmark.floor.fm.errors import FMStoreError
from benchmark.floor.fm.request import canonical_json
from benchmark.floor.fm.store import CassetteLayer, DiskStore, make_entry

MSG = [{"role": "user", "content": "Write a reward for reaching the goal."}]


def _ask(i: int) -> list[dict]:
    return [{"role": "user", "content": f"prompt {i}"}]


def _ctx(i: int) -> dict:
    """What an offline stand-in reads; one version per request, so each has its own key."""
    return {"task": "reach", "stage": "initial", "version": i}


def _live(tmp_path: Path, server: FakeOpenAI, mode: str = "auto", **cfg) -> FMGateway:
    config = FMConfig(coder_model="openai/tiny", api_base=server.base_url, backoff_s=0.01,
                      **{"timeout_s": 5, **cfg})
    return FMGateway(config, mode, store=tmp_path / "cache", cassettes=tmp_path / "cassettes")


def _standins(tmp_path: Path, mode: str = "auto", store: str = "cache") -> FMGateway:
    return FMGateway(FMConfig(), mode, store=tmp_path / store, cassettes=tmp_path / "cassettes")


def _cassette(tmp_path: Path, n: int) -> list[str]:
    """Records n stand-in answers and returns their cassette lines (sorted by key)."""
    gw = _standins(tmp_path, store="recorder")
    for i in range(n):
        gw.complete("coder", MSG, context=_ctx(i), meta={"i": i})
    out = tmp_path / "recorded.jsonl"
    export(DiskStore(tmp_path / "recorder"), out)
    return out.read_text().splitlines()


def _tampered(line: str) -> dict:
    """The entry of a cassette line with its answer changed (its checksum no longer holds)."""
    entry = json.loads(line)
    entry["response"]["text"] = "tampered"
    return entry


def _key_of(line: str) -> str:
    return json.loads(line)["key"]


# --- finish_reason ----------------------------------------------------------------------

def test_a_cut_off_answer_is_kept_with_its_finish_reason_and_flagged(tmp_path, server):
    server.finish_reason = "length"
    events: list[dict] = []
    gw = _live(tmp_path, server)
    gw.on_call = events.append
    cut = gw.complete("coder", MSG)
    assert cut.finish_reason == "length" and cut.cut_off
    entry = json.loads(DiskStore(tmp_path / "cache").get_raw(cut.key))
    assert entry["response"]["finish_reason"] == "length"
    again = _live(tmp_path, server).complete("coder", MSG)
    assert again.cached and again.cut_off  # a hit keeps saying it was cut off
    server.finish_reason = "stop"
    whole = gw.complete("coder", _ask(1))
    assert whole.finish_reason == "stop" and not whole.cut_off
    assert events[0]["cut_off"] is True and "cut_off" not in events[1]


def test_an_entry_recorded_before_finish_reasons_still_hits_as_complete(tmp_path):
    gw = _standins(tmp_path)
    first = gw.complete("coder", MSG, context=_ctx(1))
    store = DiskStore(tmp_path / "cache")
    entry = json.loads(store.get_raw(first.key))
    del entry["response"]["finish_reason"]
    old = make_entry(entry["key"], entry["request"], entry["response"], entry["meta"])
    store.put(old)
    replayed = _standins(tmp_path, "replay").complete("coder", MSG, context=_ctx(1))
    assert replayed.cached and replayed.key == first.key and replayed.text == first.text
    assert replayed.finish_reason is None and not replayed.cut_off


# --- servers that hang or answer something else -----------------------------------------

def test_a_hanging_server_is_given_up_on_within_the_timeout_and_retries(tmp_path, server):
    server.delay_s = 5.0  # a broken timeout would wait it out and get an answer: no error
    with pytest.raises(FMProviderError) as err:
        _live(tmp_path, server, timeout_s=0.5, retries=1).complete("coder", MSG)
    assert err.value.status == "timeout" and len(server.requests) == 2
    assert "gave up after 2 tries: no answer within fm.timeout_s=0.5 s each" in str(err.value)


# --- unreadable cassette lines ----------------------------------------------------------

def _cassettes_with_a_truncated_line(tmp_path: Path) -> tuple[Path, list[str]]:
    lines = _cassette(tmp_path, 2)
    folder = tmp_path / "cassettes"
    folder.mkdir()
    path = folder / "reach.jsonl"
    path.write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2] + "\n")
    return path, lines


def _ask_line(gw: FMGateway, line: str):
    """Asks ``gw`` the request a cassette line recorded."""
    return gw.complete("coder", MSG, context=_ctx(json.loads(line)["meta"]["i"]))


def test_replay_miss_names_the_cassette_line_that_could_not_be_read(tmp_path):
    path, lines = _cassettes_with_a_truncated_line(tmp_path)
    gw = _standins(tmp_path, "replay")
    assert _ask_line(gw, lines[0]).cached  # the whole line still serves
    with pytest.raises(FMReplayMiss) as err:
        gw.complete("coder", MSG, context=_ctx(1 - json.loads(lines[0])["meta"]["i"]))
    assert (f"note: {path}:2 is not JSON and could not be read; it may have held this answer"
            in str(err.value))


def test_auto_warns_once_naming_the_line_before_it_asks_the_model(tmp_path):
    path, lines = _cassettes_with_a_truncated_line(tmp_path)
    gw = _standins(tmp_path)
    with pytest.warns(UserWarning, match=f"{path}:2 is not JSON and could not be read") as seen:
        answer = gw.complete("coder", MSG, context=_ctx(1 - json.loads(lines[0])["meta"]["i"]))
    assert not answer.cached and "so 'surrogate/coder' is asked" in str(seen[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a second miss in this process says nothing more
        assert not _standins(tmp_path, store="other").complete("coder", MSG,
                                                               context=_ctx(7)).cached
    assert CassetteLayer(tmp_path / "cassettes").unreadable() == [f"{path}:2"]


# --- gzip-compressed cassettes -----------------------------------------------------------

def test_a_gzip_cassette_exports_the_same_bytes_twice_and_replays_and_imports(tmp_path):
    lines = _cassette(tmp_path, 3)
    folder = tmp_path / "cassettes"
    first, second = folder / "reach.jsonl.gz", tmp_path / "again.jsonl.gz"
    assert export(DiskStore(tmp_path / "recorder"), first) == 3
    export(DiskStore(tmp_path / "recorder"), second)
    assert first.read_bytes() == second.read_bytes()
    assert first.read_bytes()[:2] == b"\x1f\x8b"  # gzip's magic number
    assert gzip.decompress(first.read_bytes()).decode().splitlines() == lines
    gw = _standins(tmp_path, "replay")  # an empty store: only the .gz cassette can answer
    assert all(_ask_line(gw, line).cached for line in lines)
    assert import_cassette(DiskStore(tmp_path / "imported"), first) == (3, [])


def test_a_cut_off_gzip_cassette_keeps_the_lines_before_the_damage_and_says_where(tmp_path):
    lines = _cassette(tmp_path, 40)
    folder = tmp_path / "cassettes"
    folder.mkdir()
    path = folder / "reach.jsonl.gz"
    whole = gzip.compress(("\n".join(lines) + "\n").encode(), mtime=0)
    path.write_bytes(whole[: len(whole) // 2])
    layer = CassetteLayer(folder)
    kept = [line for _, line, _ in layer.items()]
    assert 0 < len(kept) < len(lines) and kept == lines[: len(kept)]
    assert layer.unreadable() == [f"{path}:{len(kept) + 1} onwards (a damaged gzip stream)"]
    gw = _standins(tmp_path, "replay")
    assert _ask_line(gw, lines[0]).cached
    with pytest.raises(FMReplayMiss) as err:
        _ask_line(gw, lines[-1])
    assert f"{path}:{len(kept) + 1} onwards" in str(err.value)
    count, problems = import_cassette(DiskStore(tmp_path / "imported"), path)
    assert count == len(kept) and "damaged gzip stream" in problems[0]


# --- a key recorded twice ---------------------------------------------------------------

def test_verify_checks_every_copy_of_a_key(tmp_path):
    lines = _cassette(tmp_path, 2)
    folder = tmp_path / "cassettes"
    folder.mkdir()
    tampered = _tampered(lines[0])
    (folder / "a.jsonl").write_text("\n".join(lines) + "\n")
    (folder / "b.jsonl").write_text(canonical_json(tampered) + "\n" + lines[1] + "\n")
    empty = DiskStore(tmp_path / "empty")
    checked, problems = verify(empty, CassetteLayer(folder))
    assert checked == 4 and len(problems) == 1
    assert f"{folder / 'b.jsonl'}:1" in problems[0] and "checksum mismatch" in problems[0]
    # The same key twice in one file: both lines are checked, too.
    (folder / "b.jsonl").unlink()
    (folder / "a.jsonl").write_text("\n".join([lines[0], canonical_json(tampered)]) + "\n")
    checked, problems = verify(empty, CassetteLayer(folder))
    assert checked == 2 and len(problems) == 1 and f"{folder / 'a.jsonl'}:2" in problems[0]


def test_a_damaged_first_copy_falls_back_to_a_whole_one(tmp_path):
    lines = _cassette(tmp_path, 1)
    folder = tmp_path / "cassettes"
    folder.mkdir()
    tampered = _tampered(lines[0])
    (folder / "a.jsonl").write_text(canonical_json(tampered) + "\n")
    (folder / "b.jsonl").write_text(lines[0] + "\n")
    with pytest.warns(UserWarning, match="checksum mismatch"):
        answer = _ask_line(_standins(tmp_path), lines[0])
    assert answer.cached and answer.text == json.loads(lines[0])["response"]["text"]
    with pytest.raises(FMDamagedEntry, match="a.jsonl:1"):  # replay: damage is an error
        _ask_line(_standins(tmp_path, "replay", store="fresh"), lines[0])
    # An export holds the copy the gateway answers with.
    out = tmp_path / "out.jsonl"
    assert export(DiskStore(tmp_path / "fresh2"), out, layer=CassetteLayer(folder)) == 1
    assert out.read_text() == lines[0] + "\n"


# --- a damaged SQLite store -------------------------------------------------------------

def _filled_store(path: Path, n: int = 300) -> list[str]:
    store = DiskStore(path)
    keys = [f"k{i:03d}" for i in range(n)]
    for k in keys:
        store.put_raw(k, "x" * 500)
    store.close()
    return keys


def test_garbage_over_cache_db_names_the_folder_and_the_fix(tmp_path):
    path = tmp_path / "cache"
    _filled_store(path)
    db = path / "cache.db"
    db.write_bytes(db.read_bytes()[:100] + b"garbage" * 2000)
    with pytest.raises(FMStoreError) as err:
        DiskStore(path)
    msg = str(err.value)
    assert f"the FM cache {path} is damaged: SQLite cannot read {db}" in msg
    assert "Move the folder aside" in msg and "committed cassettes" in msg
    with pytest.raises(FMStoreError, match="is damaged"):  # through the gateway, too
        _standins(tmp_path).complete("coder", MSG, context=_ctx(1))


def test_a_damaged_page_found_in_use_names_the_folder(tmp_path):
    path = tmp_path / "cache"
    keys = _filled_store(path)
    db = path / "cache.db"
    data = bytearray(db.read_bytes())
    data[-4096:-3996] = b"\xff" * 100  # the last page only: the store still opens
    db.write_bytes(bytes(data))
    store = DiskStore(path)
    with pytest.raises(FMStoreError, match=f"the FM cache {path} is damaged"):
        for k in keys:
            store.get_raw(k)


def test_store_and_cassette_paths_that_cannot_be_used(tmp_path):
    file = tmp_path / "file"
    file.write_text("not a folder")
    with pytest.raises(FolderError, match=f"cannot use FM cache folder {file}: a regular file"):
        DiskStore(file)
    with pytest.raises(FolderError, match="cannot use cassette /missing.jsonl: it does not"):
        import_cassette(DiskStore(tmp_path / "c"), Path("/missing.jsonl"))
    with pytest.raises(FolderError, match="cannot use cassette"):
        export(DiskStore(tmp_path / "c"), file / "out.jsonl")
    assert file.read_text() == "not a folder"
    folder = tmp_path / "d"
    folder.mkdir()
    with pytest.raises(FolderError, match=f"cannot use cassette {folder}: it is a folder"):
        export(DiskStore(tmp_path / "c"), folder)
    assert not list(tmp_path.glob("d.tmp*"))  # the write beside it is gone


def test_an_export_over_a_cassette_replaces_it_whole(tmp_path):
    lines = _cassette(tmp_path, 3)
    out = tmp_path / "out.jsonl"
    out.write_text("old\n")
    assert export(DiskStore(tmp_path / "recorder"), out) == 3
    assert out.read_text().splitlines() == lines and not list(tmp_path.glob("out.jsonl.tmp*"))


def test_a_run_on_a_damaged_cache_fails_naming_the_file(tmp_path, monkeypatch,
                                                        isolated_fm_cache):
    from benchmark.floor.errors import RunError
    from benchmark.harness.runner import RunSpec, execute, plan

    cache = tmp_path / "fm-cache"  # where isolated_fm_cache points the default store
    cache.mkdir()
    (cache / "cache.db").write_bytes(b"garbage" * 2000)
    monkeypatch.delenv("RSBENCH_FM_CACHE", raising=False)
    planned = plan(RunSpec("smoke", "reach", "llm_static", 0, (), ()), tmp_path / "runs")
    with pytest.raises(RunError) as err:
        execute(planned, None, "auto")
    assert f"failed: FMStoreError: the FM cache {cache} is damaged: SQLite cannot read " \
        f"{cache / 'cache.db'}" in str(err.value)
