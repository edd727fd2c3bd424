"""Paths a run cannot use: a file where a folder belongs, a read-only tree, a foreign folder,
and the leftovers of a killed write. Each is refused with a message naming the path, exit 2,
and nothing is written; a finished run in a read-only tree is still skipped."""

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from waiting import run_command

from benchmark.harness.run_folder import MANIFEST, remove_leftovers
from benchmark.harness.runner import RunSpec, execute, plan

REPO = Path(__file__).resolve().parents[3]
RUN = [sys.executable, "-m", "benchmark.cli.main", "run", "--task", "reach",
       "--method", "random", "--profile", "smoke", "--progress", "none"]


def _rsbench(*args, read_only: Path | None = None):
    prefix = []
    if read_only is not None and os.geteuid() == 0:
        # Root ignores permission bits: give the command a mount namespace in which the tree
        # is a read-only bind mount (writes fail with EROFS), as a real read-only disk does.
        script = ('mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && '
                  'exec "$@"')
        prefix = ["unshare", "--mount", "--", "sh", "-c", script, str(read_only)]
    return run_command([*prefix, *RUN, *args], f"rsbench {' '.join(map(str, args))}", cwd=REPO)


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_results_root_that_is_a_file_is_refused_naming_it(tmp_path):
    target = tmp_path / "results.txt"
    target.write_text("notes\n")
    done = _rsbench("--results", str(target / "runs"))
    assert done.returncode == 2, done.stderr
    assert f"a regular file stands above it, at {target}" in done.stderr
    assert "Traceback" not in done.stderr
    assert _tree(tmp_path) == ["results.txt"] and target.read_text() == "notes\n"


def test_out_that_is_a_file_is_refused_naming_it(tmp_path):
    target = tmp_path / "run"
    target.write_text("x")
    done = _rsbench("--out", str(target))
    assert done.returncode == 2, done.stderr
    assert f"cannot use --out {target}: a regular file is not a folder" in done.stderr
    assert "Traceback" not in done.stderr and target.read_text() == "x"


def test_negative_seed_and_foreign_folder_exit_2(tmp_path):
    done = _rsbench("--seed", "-1", "--results", str(tmp_path))
    assert done.returncode == 2 and "seed must be >= 0, got -1" in done.stderr
    assert _tree(tmp_path) == []
    execute(plan(RunSpec("smoke", "reach", "random", 0), tmp_path))
    done = _rsbench("--results", str(tmp_path), "--set", "run.total_steps=100")
    assert done.returncode == 2 and "belongs to another configuration" in done.stderr
    assert "Traceback" not in done.stderr


def _read_only_mount_works(root: Path) -> bool:
    probe = subprocess.run(["unshare", "--mount", "--", "sh", "-c",
                            'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && '
                            '! touch "$0/probe"', str(root)], capture_output=True)
    return probe.returncode == 0


@pytest.fixture
def read_only_results(tmp_path):
    """A results tree this test's commands can read but not write."""
    if os.geteuid() == 0:
        if not shutil.which("unshare") or not _read_only_mount_works(tmp_path):
            pytest.skip("root without mount namespaces: no way to be refused a write")
        yield tmp_path
        return
    yield tmp_path
    for path in [tmp_path, *tmp_path.rglob("*")]:
        if path.is_dir():
            path.chmod(stat.S_IRWXU)


def test_read_only_tree_skips_finished_runs_and_refuses_to_train(read_only_results):
    root = read_only_results
    execute(plan(RunSpec("smoke", "reach", "random", 0), root / "runs"))
    if os.geteuid() != 0:
        for path in [root, *root.rglob("*")]:
            path.chmod(0o555 if path.is_dir() else 0o444)
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}

    done = _rsbench("--results", str(root / "runs"), read_only=root)
    assert done.returncode == 0, done.stderr
    assert "finished, final success" in done.stdout

    done = _rsbench("--results", str(root / "runs"), "--seed", "1", read_only=root)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    assert "cannot make run folder" in done.stderr and "seed1" in done.stderr
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == before


def test_leftover_temporary_files_go_when_the_run_resumes(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "random", 0), tmp_path)
    planned.run_dir.mkdir(parents=True)
    (planned.run_dir / f"{MANIFEST}.tmp4242").write_text("{half")
    (planned.run_dir / "checkpoint.pt.tmp17").write_bytes(b"\0")
    (planned.run_dir / "notes.tmp.txt").write_text("mine")  # not a write in flight: kept
    execute(planned)
    names = sorted(p.name for p in planned.run_dir.iterdir())
    assert f"{MANIFEST}.tmp4242" not in names and "checkpoint.pt.tmp17" not in names
    assert "notes.tmp.txt" in names and MANIFEST in names
    assert remove_leftovers(planned.run_dir) == []
