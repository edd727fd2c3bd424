"""A run folder's layout (DESIGN.md section 4), in one place: its file names, where a run
lives, finding runs under results roots, and reading and writing manifests.

A run lives in ``<root>/<profile>/<task>/<method>/seed<k>/``; a folder is a run folder when
it holds a ``manifest.json``. Everything else here is what the runner, the results tables,
latency, reproduction and the figure scripts need to agree on about such a folder.
Atomic writes go to ``<name>.tmp<pid>`` in the same folder and are renamed over the target
(``os.replace`` is atomic within one filesystem, POSIX rename(2)), so a reader, a resumed
run or a crash never sees half a file.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
from collections.abc import Collection, Iterable
from pathlib import Path
from typing import Any

from benchmark.floor.errors import FolderError, RsbenchError, RunError, path_problem

# The logs the floor writes while a run trains, named once (benchmark/floor/runlog.py).
from benchmark.floor.runlog import EVALS as EVALS
from benchmark.floor.runlog import EVENTS as EVENTS
from benchmark.floor.runlog import REWARD_VERSIONS as REWARD_VERSIONS
from benchmark.floor.runlog import TRAIN as TRAIN

DEFAULT_RESULTS = Path(os.environ.get("RSBENCH_RESULTS", "results/runs"))
"""The results root runs go to unless told otherwise (``$RSBENCH_RESULTS``)."""

STUDY_PROFILES = ("budget", "learning")
"""The studies' profiles: a few methods at another schedule and budget, each study made at
its own commits. The comparison figures and tables leave their runs out, and so does
``rsbench reproduce`` unless ``--profile`` names one."""
MANIFEST = "manifest.json"
"""Resolved config, seed, versions, git commit, machine, FM models, status."""
CHECKPOINT = "checkpoint.pt"
"""Everything needed to resume exactly; git-ignored."""
LATENCY = "latency.json"
"""What ``rsbench latency`` measured for the run's deployed policy."""
RUN_LOG = "run.log"
"""A sweep child's stderr (where a failed run's report looks); git-ignored."""
LOCK = ".lock"
"""The flock that keeps two processes from writing one run; git-ignored."""
TMP_MARK = ".tmp"
"""Marks an atomic write in flight: ``<name>.tmp<pid>``."""

Wanted = Collection[Any] | str | int | None
"""A filter of ``find_runs``: one value, a collection of values, or None (any)."""


def run_path(root: Path | str, profile: str, task: str, method: str, seed: int) -> Path:
    """Returns the folder of a run: ``<root>/<profile>/<task>/<method>/seed<seed>``."""
    return Path(root) / profile / task / method / f"seed{seed}"


def is_run(path: Path | str) -> bool:
    """Returns whether ``path`` is a run folder (it holds a manifest)."""
    return (Path(path) / MANIFEST).is_file()


def is_temporary(name: str) -> bool:
    """Returns whether a file name is an atomic write in flight (``<name>.tmp<pid>``)."""
    return TMP_MARK in name


_LEFTOVER = re.compile(rf".+{re.escape(TMP_MARK)}\d+$")


def remove_leftovers(run_dir: Path | str) -> list[Path]:
    """Deletes the ``<name>.tmp<pid>`` files a killed process left in a run folder.

    Only the holder of the folder's lock may call it: then no write is in flight, and what
    is left is a write that never reached its rename (its target still holds the last
    complete version). Returns the files removed.
    """
    removed = []
    for path in Path(run_dir).rglob(f"*{TMP_MARK}*"):
        if path.is_file() and _LEFTOVER.fullmatch(path.name):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def check_folder_path(path: Path | str, what: str) -> None:
    """Refuses a folder path that cannot be made: a regular file stands on it or above it.

    Nothing is created; a path that does not exist yet is fine (it is made when the run
    starts), as long as its nearest existing ancestor is a folder.

    Args:
        path: the folder wanted.
        what: how the user gave it, for the message ("--out", "the results root").
    """
    here = Path(path)
    for folder in (here, *here.parents):
        if folder.exists():
            if not folder.is_dir():
                where = "is" if folder == here else f"stands above it, at {folder}; it is"
                raise FolderError(f"cannot use {what} {here}: a regular file {where} not a "
                                  "folder; give a folder path")
            return


def make_folder(path: Path | str, what: str = "run folder") -> None:
    """Makes a folder and its parents, naming the path and the fix when that fails."""
    try:
        Path(path).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        problem = path_problem(exc, "folder")
        if exc.filename is not None and Path(exc.filename) != Path(path):
            raise FolderError(f"cannot make {what} {path}: {problem}") from None
        raise FolderError(f"cannot make {what} {path}: {str(problem).split(': ', 1)[1]}") from None


def _matches(value: Any, wanted: Wanted) -> bool:
    if wanted is None:
        return True
    if isinstance(wanted, (str, int)):
        return value == wanted
    return value in wanted


def runs_under(paths: Iterable[Path | str]) -> list[Path]:
    """Returns the run folders under each of ``paths`` (run folders or roots holding them at
    any depth), each once and in order, for commands given PATH arguments.

    Raises:
        FolderError: a path does not exist.
        RsbenchError: a path holds no run folder (checked for every path before any is used).
    """
    found: dict[Path, Path] = {}
    for path in map(Path, paths):
        if not path.exists():
            raise FolderError(f"{path} does not exist; give run folders or results roots "
                              "holding them (e.g. results/runs)")
        runs = find_runs(path)
        if not runs:
            raise RsbenchError(f"no runs under {path}: a run folder holds a {MANIFEST}; give "
                               "run folders or results roots holding them (e.g. results/runs)")
        for run_dir in runs:
            found.setdefault(run_dir.resolve(), run_dir)
    return list(found.values())


def find_runs(roots: Iterable[Path | str] | Path | str, *, status: Wanted = None,
              task: Wanted = None, method: Wanted = None, seed: Wanted = None,
              profile: Wanted = None) -> list[Path]:
    """Returns the run folders under ``roots``, each root's sorted, optionally filtered.

    A root that is itself a run folder gives just itself; a root that does not exist gives
    none. Filters compare with the manifest (read only when a filter is given), each one
    value or a collection of accepted values.

    Args:
        roots: results roots, run folders, or any folders holding runs at any depth.
        status: e.g. "finished".
        task: task name(s).
        method: method name(s).
        seed: seed(s).
        profile: profile name(s).

    Raises:
        RunError: a filter was given and a manifest is damaged.
    """
    if isinstance(roots, (str, Path)):
        roots = [roots]
    runs: list[Path] = []
    for root in map(Path, roots):
        runs += [root] if is_run(root) else sorted(p.parent for p in root.rglob(MANIFEST))
    filters = {"status": status, "task": task, "method": method, "seed": seed,
               "profile": profile}
    if all(f is None for f in filters.values()):
        return runs
    out = []
    for run_dir in runs:
        manifest = read_manifest(run_dir)
        if all(_matches(manifest.get(key), wanted) for key, wanted in filters.items()):
            out.append(run_dir)
    return out


def read_manifest(run_dir: Path | str) -> dict[str, Any]:
    """Returns a run folder's manifest.

    Raises:
        RunError: the folder has no manifest, or it cannot be read (naming the file).
    """
    path = Path(run_dir) / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RunError(f"{run_dir} is not a run folder (no {MANIFEST})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunError(f"manifest {path} is unreadable ({exc}); move the folder aside") from None
    if not isinstance(manifest, dict):
        raise RunError(f"manifest {path} is not a JSON object; move the folder aside")
    return manifest


def read_attempts(run_dir: Path | str) -> list[dict[str, Any]]:
    """Returns every saved synthesis attempt of a run (``reward_versions/attempts.jsonl``),
    in order.

    Raises:
        RsbenchError: the run synthesized no reward program.
    """
    index = Path(run_dir) / REWARD_VERSIONS / "attempts.jsonl"
    if not index.exists():
        raise RsbenchError(f"{run_dir} has no {REWARD_VERSIONS}/attempts.jsonl (no reward "
                           "programs were synthesized in this run)")
    return [json.loads(line) for line in index.read_text(encoding="utf-8").splitlines() if line]


def manifest_bytes(manifest: dict[str, Any]) -> bytes:
    """Returns the bytes of ``manifest.json`` for a manifest (sorted keys, indent 2)."""
    return (json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n").encode()


def temporary_path(path: Path) -> Path:
    """Returns where an atomic write of ``path`` goes first: ``<name>.tmp<pid>`` beside it."""
    return path.with_name(f"{path.name}{TMP_MARK}{os.getpid()}")


def fsync_folder(folder: Path) -> None:
    """Flushes a folder's entries to disk, so a rename into it survives a power cut."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, data: bytes, sync_folder: bool = True) -> None:
    """Writes ``data`` to ``path`` through a temporary file in the same folder.

    Args:
        path: the file to (re)place.
        data: its new content.
        sync_folder: also flush the folder entry (callers writing many files do it once).
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if sync_folder:
        fsync_folder(path.parent)


def write_manifest(run_dir: Path | str, manifest: dict[str, Any]) -> None:
    """Writes a run folder's ``manifest.json`` atomically."""
    atomic_write(Path(run_dir) / MANIFEST, manifest_bytes(manifest))


class FolderLock:
    """An exclusive flock on a run folder, so two processes never write one run."""

    def __init__(self, run_dir: Path) -> None:
        self.path = Path(run_dir) / LOCK

    def __enter__(self) -> FolderLock:
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            if exc.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
                raise
            raise FolderError(
                f"run folder {self.path.parent} cannot be written ({exc.strerror} on "
                f"{self.path.name}); this run needs to write there. Finished runs in a "
                "read-only tree are still read and skipped; to train, give a writable "
                "--results (or --out), or fix the folder's permissions") from None
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self.fd)
            raise RunError(f"run folder {self.path.parent} is in use by another process") from None
        return self

    def __exit__(self, *exc: object) -> None:
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)
