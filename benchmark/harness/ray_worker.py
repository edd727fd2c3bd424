"""A run as a Ray task: its folder carried both ways, and what the task does on its worker.

The driver (benchmark/harness/ray_sweep.py) sends a ``RunTask``: the planned run, its profile's
text and its folder's files. ``run_task`` unpacks them into a temporary folder, runs there
the same child ``rsbench run`` process the local pool runs, and streams back progress and
the files that changed; ``write_folder`` is how the driver puts them into the real run folder.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.floor import numerics
from benchmark.floor.errors import RunError
from benchmark.harness.run_folder import (
    CHECKPOINT,
    MANIFEST,
    RUN_LOG,
    atomic_write,
    fsync_folder,
    is_temporary,
    manifest_bytes,
)
from benchmark.harness.runner import PlannedRun
from benchmark.harness.sweep import PROGRESS_PREFIX, child_command

TMP_PREFIX = "rsbench-ray-"
"""Temporary run folders on workers are TMP_PREFIX<worker pid>-<random>."""


@dataclass(frozen=True)
class RunTask:
    """What one Ray task gets: the run, its profile's text and its folder's files."""

    planned: PlannedRun
    """The run as the driver planned it (its run id is checked against the worker's)."""
    profile_text: str
    """The profile file's text, so the worker resolves the driver's profile exactly."""
    files: dict[str, bytes]
    """The run folder's files by relative path: empty for a new run, a checkpoint to resume."""
    fm_mode: str | None
    """``--fm-mode`` of the sweep (None: RSBENCH_FM_MODE or auto)."""
    env: dict[str, str]
    """Variables the child run needs from the driver (RSBENCH_*, MUJOCO_GL)."""
    sync_s: float
    """Least seconds between two mid-run syncs of the folder back to the driver."""


def _listed(run_dir: Path) -> list[Path]:
    """Returns the files of a run folder worth carrying, the checkpoint first.

    Skipped: dot files (the folder lock) and ``*.tmp*`` (atomic writes in flight). Reading the
    checkpoint before the logs keeps a copy taken mid-run consistent: the logs only grow while
    the run goes on, so they are at least as long as the checkpoint records (runlog.py).
    """
    files = [p for p in run_dir.rglob("*") if p.is_file()
             and not any(part.startswith(".") or is_temporary(part)
                         for part in p.relative_to(run_dir).parts)]
    return sorted(files, key=lambda p: (p.name != CHECKPOINT, p.as_posix()))


def read_folder(run_dir: Path) -> dict[str, bytes]:
    """Returns every file of a run folder by its path relative to the folder."""
    if not run_dir.is_dir():
        return {}
    return {p.relative_to(run_dir).as_posix(): p.read_bytes() for p in _listed(run_dir)}


class FolderSync:
    """Tells which files of a folder changed (size or mtime) since the last call."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self._seen: dict[str, tuple[int, int]] = {}

    def changed(self, mark_only: bool = False) -> dict[str, bytes]:
        """Returns the changed files' contents (none when ``mark_only``) and remembers them."""
        out: dict[str, bytes] = {}
        for path in _listed(self.run_dir):
            rel = path.relative_to(self.run_dir).as_posix()
            try:
                st = path.stat()
                if self._seen.get(rel) != (st.st_size, st.st_mtime_ns):
                    # Stat before read: a file that grows in between is simply sent again.
                    self._seen[rel] = (st.st_size, st.st_mtime_ns)
                    if not mark_only:
                        out[rel] = path.read_bytes()
            except FileNotFoundError:
                continue
        return out


def _safe_path(root: Path, rel: str) -> Path:
    path = root / rel
    if Path(rel).is_absolute() or ".." in Path(rel).parts:
        raise RunError(f"refusing to write {rel!r} outside the run folder {root}")
    return path


def _localize(task: RunTask, tmp: Path) -> PlannedRun:
    """Returns the run placed in ``tmp`` with its profile written there under the same name.

    The profile travels as text, so a worker resolves exactly the driver's profile (a file
    named ``<name>.toml`` keeps the profile's name, which is part of the run id).
    """
    profile_file = tmp / f"{task.planned.profile.name}.toml"
    profile_file.write_text(task.profile_text, encoding="utf-8")
    profile = dataclasses.replace(task.planned.profile, path=profile_file)
    return dataclasses.replace(task.planned, profile=profile, run_dir=tmp / "run")


def _remove_stale_folders() -> None:
    """Removes the temporary folders of tasks whose worker died (named by the worker's pid)."""
    for folder in Path(tempfile.gettempdir()).glob(f"{TMP_PREFIX}*-*"):
        try:
            os.kill(int(folder.name[len(TMP_PREFIX):].split("-", 1)[0]), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except (ValueError, PermissionError):
            continue  # not ours, or a live process of another user


def run_task(task: RunTask) -> Iterator[dict[str, Any]]:
    """Runs one run on a Ray worker and yields messages: started, progress (with files), exit.

    The child gets ``RSBENCH_PARENT_PID``, so Linux kills it when this worker dies
    (cli._die_with_parent): a lost worker leaves no run behind to write a stale folder.
    """
    _remove_stale_folders()
    tmp = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{os.getpid()}-"))
    try:
        planned = _localize(task, tmp)
        planned.run_dir.mkdir()
        for rel, data in task.files.items():
            path = _safe_path(planned.run_dir, rel)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        sync = FolderSync(planned.run_dir)
        sync.changed(mark_only=True)
        threads = str(planned.config.run.torch_threads)
        env = numerics.environment_for(planned.config.run.portable_numerics, {
            **os.environ, **task.env, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads,
            "RSBENCH_PARENT_PID": str(os.getpid())})
        with open(planned.run_dir / RUN_LOG, "ab") as log:
            log.write(f"[ray executor] node {socket.gethostname()}, worker pid {os.getpid()}: "
                      f"{planned.run_dir} here stands for the driver's "
                      f"{task.planned.run_dir}\n".encode())
            log.flush()
            proc = subprocess.Popen(child_command(planned, task.fm_mode), stdout=subprocess.PIPE,
                                    stderr=log, env=env, text=True)
        yield {"kind": "started", "node": socket.gethostname(), "pid": os.getpid()}
        last_sync = time.monotonic()
        assert proc.stdout is not None
        for line in proc.stdout:
            if not line.startswith(PROGRESS_PREFIX):
                continue
            msg = json.loads(line[len(PROGRESS_PREFIX):])
            files: dict[str, bytes] = {}
            if msg["state"] == "running" and time.monotonic() - last_sync >= task.sync_s:
                files, last_sync = sync.changed(), time.monotonic()
            yield {"kind": "progress", "state": msg["state"], "step": msg["step"],
                   "total": msg["total"], "files": files}
        returncode = proc.wait()
        yield {"kind": "exit", "returncode": returncode, "files": sync.changed()}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_folder(run_dir: Path, files: dict[str, bytes], planned: PlannedRun) -> None:
    """Writes files a worker sent into the real run folder: logs, checkpoint, manifest.

    Each file is replaced atomically and the order keeps the folder resumable whatever the
    driver's fate: a checkpoint never points past its logs, and the manifest (which says
    "finished") comes last. The manifest's ``profile_file`` is set back to the driver's file,
    the one the worker's copy was made from.

    Raises:
        RunError: the worker resolved another run id (its rsbench differs from the driver's).
    """
    if MANIFEST in files:
        manifest = json.loads(files[MANIFEST])
        if manifest.get("run_id") != planned.run_id:
            raise RunError(
                f"the worker resolved run id {manifest.get('run_id')} for {planned.run_dir}, the "
                f"driver {planned.run_id}: install the same rsbench (and its dependencies) on "
                "every node; nothing of this run was written")
        manifest["profile_file"] = str(planned.profile.path)
        files = {**files, MANIFEST: manifest_bytes(manifest)}
    order = sorted(files, key=lambda rel: (rel == MANIFEST, rel == CHECKPOINT, rel))
    dirs = set()
    for rel in order:
        path = _safe_path(run_dir, rel)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, files[rel], sync_folder=False)
        dirs.add(path.parent)
    for folder in dirs:
        fsync_folder(folder)
