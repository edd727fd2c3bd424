"""A run's TensorBoard event file, read back with TensorBoard's own reader."""

import argparse
import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import (
    SCALARS,
    TENSORS,
    EventAccumulator,
)
from tensorboard.util import tensor_util

from benchmark.cli.tensorboard import add_parser, cmd_tensorboard
from benchmark.floor.errors import RsbenchError, RunError
from benchmark.floor.tensorboard_log import EVENT_FILE, TENSORBOARD, write_tensorboard
from benchmark.harness.run_folder import MANIFEST, remove_leftovers
from benchmark.harness.runner import RunSpec, execute, plan

TRAIN_CSV = """step,name,value
100,train/subgoal_reached,0.25
100,train/subgoal_gap,0.13380753993988037
200,train/subgoal_reached,0.5
200,train/subgoal_gap,0.1
300,train/subgoal_reached,0.75
"""
EVALS_CSV = """step,episodes,success_rate,return,latency_aware_success
0,2,0.0,-50.0,0.0
150,2,0.5,-31.25,0.5
300,2,1.0,-12.5,0.5
"""
EVENTS = [
    {"step": 0, "kind": "reward_version", "version": 1, "reason": "initial", "batched": True},
    {"step": 120, "kind": "fm_call", "model": "surrogate/coder"},
    {"step": 250, "kind": "reward_version", "version": 2, "reason": "refine", "batched": True},
]


def _run_folder(path: Path) -> Path:
    """A hand-written run folder with a partial last train row, as a SIGKILL leaves one."""
    path.mkdir(parents=True)
    (path / MANIFEST).write_text("{}\n")
    (path / "train.csv").write_text(TRAIN_CSV + "400,train/subgo")
    (path / "evals.csv").write_text(EVALS_CSV)
    (path / "events.jsonl").write_text("".join(json.dumps(e) + "\n" for e in EVENTS))
    return path


def _expected(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Each tag's (step, float32 value) from the CSVs, read here without the module."""
    out: dict[str, list[tuple[int, float]]] = {}
    for row in csv.DictReader((run_dir / "train.csv").read_text().splitlines(True)):
        if row["value"] is not None:  # the partial last row has no value field
            out.setdefault(row["name"], []).append((int(row["step"]), row["value"]))
    for row in csv.DictReader((run_dir / "evals.csv").read_text().splitlines(True)):
        for column, value in row.items():
            if column != "step":
                out.setdefault(f"eval/{column}", []).append((int(row["step"]), value))
    return {tag: [(s, float(np.float32(v))) for s, v in rows] for tag, rows in out.items()}


def _read_back(run_dir: Path) -> tuple[dict[str, list[tuple[int, float]]], list[tuple[int, str]]]:
    """The scalars and reward-version texts TensorBoard reads from the run's event folder."""
    acc = EventAccumulator(str(run_dir / TENSORBOARD), size_guidance={SCALARS: 0, TENSORS: 0})
    acc.Reload()
    scalars = {tag: [(e.step, e.value) for e in acc.Scalars(tag)]
               for tag in acc.Tags()["scalars"]}
    for tag in scalars:
        assert all(e.wall_time == e.step for e in acc.Scalars(tag)), tag
    texts = [(e.step, tensor_util.make_ndarray(e.tensor_proto).item().decode())
             for e in acc.Tensors("reward_version")]
    return scalars, texts


def test_event_file_holds_every_scalar_and_reward_version(tmp_path):
    run_dir = _run_folder(tmp_path / "run")
    written = write_tensorboard(run_dir)
    assert written.path == run_dir / TENSORBOARD / EVENT_FILE
    assert (written.scalars, written.reward_versions) == (5 + 3 * 4, 2)
    scalars, texts = _read_back(run_dir)
    assert scalars == _expected(run_dir)
    assert scalars["train/subgoal_reached"] == [(100, 0.25), (200, 0.5), (300, 0.75)]
    assert scalars["eval/latency_aware_success"] == [(0, 0.0), (150, 0.5), (300, 0.5)]
    assert texts == [(0, "v1 (initial)"), (250, "v2 (refine)")]
    assert os.listdir(run_dir / TENSORBOARD) == [EVENT_FILE]


def test_same_logs_give_the_same_bytes_anywhere_and_other_logs_other_bytes(tmp_path):
    first = write_tensorboard(_run_folder(tmp_path / "a")).path.read_bytes()
    assert write_tensorboard(tmp_path / "a").path.read_bytes() == first
    assert write_tensorboard(_run_folder(tmp_path / "b" / "c")).path.read_bytes() == first
    with open(tmp_path / "a" / "evals.csv", "a") as f:
        f.write("400,2,1.0,-10.0,1.0\n")
    assert write_tensorboard(tmp_path / "a").path.read_bytes() != first


def test_a_failed_rewrite_keeps_the_previous_file_and_leaves_no_temporary(tmp_path,
                                                                         monkeypatch):
    run_dir = _run_folder(tmp_path / "run")
    before = write_tensorboard(run_dir).path.read_bytes()
    (run_dir / "evals.csv").write_text(EVALS_CSV + "400,2,1.0,-10.0,1.0\n")

    def fail(src, dst):
        raise OSError(28, "No space left on device", str(dst))

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        write_tensorboard(run_dir)
    assert os.listdir(run_dir / TENSORBOARD) == [EVENT_FILE]
    assert (run_dir / TENSORBOARD / EVENT_FILE).read_bytes() == before


def test_the_temporary_name_is_one_a_resumed_run_removes(tmp_path, monkeypatch):
    run_dir = _run_folder(tmp_path / "run")
    monkeypatch.setattr(os, "replace", lambda src, dst: None)  # killed before the rename
    write_tensorboard(run_dir)
    left = os.listdir(run_dir / TENSORBOARD)
    assert len(left) == 1 and "tfevents" not in left[0]  # TensorBoard never reads it
    assert [p.name for p in remove_leftovers(run_dir)] == left


def test_a_damaged_row_names_its_file_and_line(tmp_path):
    run_dir = _run_folder(tmp_path / "run")
    (run_dir / "evals.csv").write_text(EVALS_CSV.replace("150,2,0.5", "150,2,oops"))
    with pytest.raises(RunError, match=r"evals\.csv line 3: .*'oops'.*move the run folder"):
        write_tensorboard(run_dir)


def _cli(paths: list[Path]) -> int:
    parser = argparse.ArgumentParser(prog="rsbench")
    add_parser(parser.add_subparsers(dest="command"))
    return cmd_tensorboard(parser.parse_args(["tensorboard", *map(str, paths)]))


def test_cli_writes_every_run_under_the_paths(tmp_path, capsys):
    runs = [_run_folder(tmp_path / "runs" / "smoke" / "reach" / m / "seed0")
            for m in ("hier", "vgrs")]
    single = _run_folder(tmp_path / "other")
    assert _cli([tmp_path / "runs", single]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:3] == [f"{r / TENSORBOARD / EVENT_FILE}  (17 scalars, 2 reward versions)"
                         for r in (*runs, single)]
    assert lines[3].startswith("wrote the TensorBoard events of 3 runs; view them with: "
                               "tensorboard --logdir ")
    assert all(_read_back(r)[0] == _expected(r) for r in (*runs, single))


@pytest.mark.parametrize("make", [False, True], ids=["missing", "empty"])
def test_cli_refuses_a_path_without_runs_before_writing_any(tmp_path, make):
    run_dir = _run_folder(tmp_path / "run")
    empty = tmp_path / "empty"
    if make:
        empty.mkdir()
    # One refusal for every command given PATHs (run_folder.runs_under).
    why = (f"no runs under {empty}: a run folder holds a manifest\\.json" if make
           else f"{empty} does not exist; give run folders")
    with pytest.raises(RsbenchError, match=why):
        _cli([run_dir, empty])
    assert not (run_dir / TENSORBOARD).exists()


@pytest.mark.usefixtures("isolated_fm_cache")
def test_a_smoke_run_event_file_matches_its_logs(tmp_path):
    manifest = execute(plan(RunSpec("smoke", "reach", "llm_static", 0), tmp_path))
    run_dir, = {p.parent for p in tmp_path.rglob(MANIFEST)}
    assert manifest["status"] == "finished"
    first = write_tensorboard(run_dir).path.read_bytes()
    scalars, texts = _read_back(run_dir)
    expected = _expected(run_dir)
    assert scalars == expected
    assert {"train/subgoal_reached", "eval/success_rate"} <= set(scalars)
    assert [s for s, _ in scalars["eval/success_rate"]] == [0, 100, 200]
    assert texts == [(0, "v1 (initial)")]
    assert write_tensorboard(run_dir).path.read_bytes() == first
