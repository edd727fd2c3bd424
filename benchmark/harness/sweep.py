"""Sweeps: methods x tasks x seeds over a local pool of worker processes.

Each run is a child ``rsbench run`` process writing its own folder, so a crash stays in its
run, and the parent only schedules and displays. Children die with the parent (Linux
``PR_SET_PDEATHSIG``) and each run folder is locked while written, so a sweep killed with
SIGKILL and relaunched resumes every unfinished run from its checkpoint, once.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from benchmark.errors import RsbenchError, UnknownNameError, unknown_name_message
from benchmark.harness.run_folder import RUN_LOG
from benchmark.harness.runner import PlannedRun, RunSpec, plan, run_status
from envs import get_task
from methods import get_method

PROGRESS_PREFIX = "@@rsbench-progress "


def parse_seeds(text: str) -> list[int]:
    """Parses "0-4", "0,2,7" or "3" (and mixes, "0-2,5") into a sorted list of seeds."""
    seeds: set[int] = set()
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        try:
            if "-" in part:
                lo_text, hi_text = part.split("-", 1)
                lo, hi = int(lo_text), int(hi_text)
                if lo > hi:
                    raise RsbenchError(
                        f"seed range '{part}' is empty (start {lo} > end {hi}); "
                        f"write it as {hi}-{lo}"
                    )
                seeds.update(range(lo, hi + 1))
            else:
                seeds.add(int(part))
        except ValueError:
            raise RsbenchError(
                f"cannot read seeds '{text}': use a range like 0-4, a list like 0,2,7, or both"
            ) from None
    if not seeds:
        raise RsbenchError(f"no seeds in '{text}'")
    return sorted(seeds)


def parse_names(text: str, known: Sequence[str], kind: str) -> list[str]:
    """Parses a comma list of names ("all" for every registered one), checking each."""
    if text.strip() == "all":
        return list(known)
    names = [n.strip() for n in text.split(",") if n.strip()]
    for name in names:
        if name not in known:
            raise UnknownNameError(unknown_name_message(kind, name, known))
    if not names:
        raise RsbenchError(f"no {kind}s given")
    return names


@dataclass
class RunState:
    """What the parent knows about one run of the sweep."""

    planned: PlannedRun
    state: str = "pending"  # pending, running, finished, skipped, failed
    step: int = 0
    total: int = 0
    started: float = 0.0
    first_step: int | None = None
    returncode: int | None = None
    error: str | None = None
    """Why a run failed when it was not its own exit code (a Ray worker lost, a locked folder)."""
    proc: subprocess.Popen | None = field(default=None, repr=False)

    @property
    def label(self) -> str:
        spec = self.planned.spec
        return f"{spec.task}/{spec.method}/seed{spec.seed}"

    def eta_s(self) -> float | None:
        """Returns the seconds left at the rate seen since this process started the run."""
        if self.state != "running" or self.first_step is None or self.step <= self.first_step:
            return None
        rate = (self.step - self.first_step) / max(time.monotonic() - self.started, 1e-9)
        return (self.total - self.step) / rate


def plan_sweep(tasks: list[str], methods: list[str], seeds: list[int], profile: str,
               overrides: tuple[str, ...], results_root: Path | None,
               fm_models: tuple[tuple[str, str], ...] = (),
               only_supported: bool = False) -> list[PlannedRun]:
    """Plans every run (validating every config before anything starts).

    ``only_supported`` leaves out the (task, method) pairs whose method does not run on the
    task (``Method.supports``), as a sweep over ``all`` methods does; otherwise such a pair
    is an error.
    """
    pairs = [(t, m) for t in tasks for m in methods
             if not only_supported or get_method(m).supports(get_task(t)) is None]
    runs = [plan(RunSpec(profile, t, m, s, overrides, fm_models), results_root)
            for t, m in pairs for s in seeds]
    for run in runs:
        run_status(run)  # raises now if a folder belongs to another configuration
    return runs


def child_command(planned: PlannedRun, fm_mode: str | None) -> list[str]:
    """Returns the `rsbench run` command of one run of a sweep (progress as JSON lines)."""
    spec = planned.spec
    cmd = [sys.executable, "-m", "benchmark.harness.cli", "run", "--task", spec.task,
           "--method", spec.method, "--seed", str(spec.seed),
           "--profile", str(planned.profile.path), "--out", str(planned.run_dir),
           "--progress", "jsonl"]
    for text in spec.overrides:
        cmd += ["--set", text]
    for role, model in spec.fm_models:
        cmd += [f"--{role}-model", model]
    if fm_mode:
        cmd += ["--fm-mode", fm_mode]
    return cmd


def _start(run: RunState, fm_mode: str | None) -> None:
    threads = str(run.planned.config.run.torch_threads)
    env = {**os.environ, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads,
           "RSBENCH_PARENT_PID": str(os.getpid())}
    run.planned.run_dir.mkdir(parents=True, exist_ok=True)
    with open(run.planned.run_dir / RUN_LOG, "ab") as log:
        run.proc = subprocess.Popen(child_command(run.planned, fm_mode), stdout=subprocess.PIPE,
                                    stderr=log, env=env, text=True)
    run.state, run.started = "running", time.monotonic()
    threading.Thread(target=_read_progress, args=(run,), daemon=True).start()


def _read_progress(run: RunState) -> None:
    assert run.proc is not None and run.proc.stdout is not None
    for line in run.proc.stdout:
        if line.startswith(PROGRESS_PREFIX):
            msg = json.loads(line[len(PROGRESS_PREFIX):])
            run.step, run.total = msg["step"], msg["total"]
            if run.first_step is None:
                run.first_step = run.step
            if msg["state"] == "skipped":
                run.state = "skipped"


def run_local(runs: list[PlannedRun], workers: int, display,
              fm_mode: str | None = None) -> list[RunState]:
    """Runs the planned runs on ``workers`` child processes; returns their final states."""
    states = [RunState(r, total=r.config.run.total_steps) for r in runs]
    for s in states:
        if run_status(s.planned) == "finished":
            s.state, s.step = "skipped", s.total
    pending = [s for s in states if s.state == "pending"]
    active: list[RunState] = []
    display.start(states)
    try:
        while pending or active:
            while pending and len(active) < workers:
                run = pending.pop(0)
                _start(run, fm_mode)
                active.append(run)
            time.sleep(0.1)
            for run in list(active):
                assert run.proc is not None
                if run.proc.poll() is not None:
                    run.returncode = run.proc.returncode
                    if run.returncode == 0:
                        run.state = "skipped" if run.state == "skipped" else "finished"
                        run.step = run.total
                    else:
                        run.state = "failed"
                    active.remove(run)
            display.update(states)
    finally:
        for run in active:
            if run.proc is not None and run.proc.poll() is None:
                run.proc.kill()
        display.stop(states)
    return states


def log_tail(run_dir: Path, lines: int = 5) -> str:
    """Returns the last lines of a run's run.log (the child's stderr)."""
    path = Path(run_dir) / RUN_LOG
    if not path.exists():
        return ""
    text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    return "\n".join(text[-lines:])
