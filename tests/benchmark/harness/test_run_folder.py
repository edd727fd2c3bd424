"""The run-folder module: layout, finding runs, reading and writing manifests."""

import ast
import json
import os
from pathlib import Path

import pytest

from benchmark.floor.errors import RunError
from benchmark.floor.runlog import EVENTS, RunLog, read_events
from benchmark.harness import run_folder
from benchmark.harness.run_folder import (
    MANIFEST,
    FolderLock,
    find_runs,
    read_manifest,
    run_path,
    write_manifest,
)
from benchmark.harness.runner import RunSpec, plan

REPO = Path(__file__).resolve().parents[3]


def _run(root, profile="quick", task="maze", method="vgrs", seed=0, status="finished"):
    run_dir = run_path(root, profile, task, method, seed)
    run_dir.mkdir(parents=True)
    write_manifest(run_dir, {"profile": profile, "task": task, "method": method, "seed": seed,
                             "status": status})
    return run_dir


def test_a_planned_run_lives_at_its_layout_path(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "random", 2), tmp_path)
    assert planned.run_dir == tmp_path / "smoke" / "reach" / "random" / "seed2"
    assert planned.run_dir == run_path(tmp_path, "smoke", "reach", "random", 2)


def test_the_floor_writes_the_logs_under_the_names_the_harness_reads():
    assert RunLog.FILES == (run_folder.EVALS, run_folder.TRAIN, run_folder.EVENTS)


def test_a_manifest_is_written_atomically_and_reads_back(tmp_path):
    manifest = {"run_id": "abc", "seed": 1, "status": "running", "when": Path("/x")}
    write_manifest(tmp_path, manifest)
    # The stored format: sorted keys, indent 2, non-JSON values as str, a final newline.
    text = json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n"
    assert (tmp_path / MANIFEST).read_text() == text
    assert sorted(os.listdir(tmp_path)) == [MANIFEST]  # no manifest.json.tmpNNNN left
    assert read_manifest(tmp_path) == {**manifest, "when": "/x"}


def test_a_failed_write_keeps_the_old_manifest_and_leaves_no_temporary(tmp_path, monkeypatch):
    write_manifest(tmp_path, {"status": "running"})

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        write_manifest(tmp_path, {"status": "finished"})
    assert read_manifest(tmp_path) == {"status": "running"}
    assert sorted(os.listdir(tmp_path)) == [MANIFEST]


@pytest.mark.parametrize("content, says", [(None, "no manifest.json"),
                                           ('{"status": "fin', "unreadable"),
                                           ("[1, 2]", "not a JSON object")])
def test_a_missing_or_damaged_manifest_is_an_error_naming_it(tmp_path, content, says):
    if content is not None:
        (tmp_path / MANIFEST).write_text(content)
    with pytest.raises(RunError, match=says) as err:
        read_manifest(tmp_path)
    assert str(tmp_path) in str(err.value)


def test_runs_are_found_under_roots_and_filtered_by_their_manifest(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    maze0 = _run(a, seed=0)
    maze1 = _run(a, seed=1, status="failed")
    reach = _run(a, task="reach", method="sac", seed=0)
    other = _run(b, profile="smoke", seed=3)
    assert find_runs(a) == sorted([maze0, maze1, reach])
    assert find_runs([a, b]) == [*sorted([maze0, maze1, reach]), other]
    assert find_runs(maze1) == [maze1]  # a run folder is its own root
    assert find_runs(tmp_path / "missing") == []
    assert find_runs([a, b], status="finished") == [maze0, reach, other]
    assert find_runs([a, b], task="maze", seed=[1, 3]) == [maze1, other]
    assert find_runs(a, method=("sac",)) == [reach]
    assert find_runs(a, task="maze", method="vgrs", seed=0, status="finished") == [maze0]


def test_a_damaged_manifest_is_reported_when_filtering(tmp_path):
    run_dir = _run(tmp_path)
    (run_dir / MANIFEST).write_text("{")
    assert find_runs(tmp_path) == [run_dir]  # listing reads no manifest
    with pytest.raises(RunError, match="unreadable"):
        find_runs(tmp_path, status="finished")


def test_the_committed_runs_are_all_found_at_their_layout_paths():
    root = REPO / "results" / "runs"
    runs = find_runs(root)
    assert runs and len(runs) == len(list(root.glob("*/*/*/seed*/" + MANIFEST)))
    for run_dir in runs:
        m = read_manifest(run_dir)
        assert run_dir == run_path(root, m["profile"], m["task"], m["method"], m["seed"])


def test_a_locked_run_folder_is_refused(tmp_path):
    held = FolderLock(tmp_path).__enter__()
    with pytest.raises(RunError, match="in use by another process"), FolderLock(tmp_path):
        pass
    held.__exit__(None, None, None)
    with FolderLock(tmp_path):  # released on exit
        pass


def test_no_other_module_spells_the_run_folder_names():
    names = {getattr(run_folder, n) for n in ("MANIFEST", "EVALS", "TRAIN", "EVENTS",
                                               "REWARD_VERSIONS", "CHECKPOINT", "LATENCY",
                                               "RUN_LOG", "LOCK")}
    files = [*(REPO / "benchmark").rglob("*.py"), *(REPO / "methods").rglob("*.py"),
             *(REPO / "paper").glob("*.py")]
    offenders = []
    for path in files:
        rel = path.relative_to(REPO).as_posix()
        if rel in ("benchmark/harness/run_folder.py", "benchmark/floor/runlog.py"):
            continue
        tree = ast.parse(path.read_text())
        # Pieces of f-strings are other files' names (the FM store's per-key ".lock").
        pieces = {id(v) for n in ast.walk(tree) if isinstance(n, ast.JoinedStr) for v in n.values}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and (
                    node.value in names or "seed*" in node.value) and id(node) not in pieces:
                offenders.append(f"{rel}:{node.lineno} {node.value!r}")
    assert not offenders, "use benchmark.harness.run_folder instead: " + ", ".join(offenders)


def test_read_events_filters_by_kind_and_skips_a_partial_last_line(tmp_path):
    assert read_events(tmp_path) == []  # no file yet: no events
    (tmp_path / EVENTS).write_text('{"kind": "a", "step": 0}\n{"kind": "b", "step": 1}\n'
                                   '{"kind": "a", "st')
    assert [e["step"] for e in read_events(tmp_path)] == [0, 1]
    assert read_events(tmp_path, "b") == [{"kind": "b", "step": 1}]
