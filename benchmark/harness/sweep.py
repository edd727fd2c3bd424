"""Sweeps: methods x tasks x seeds over a local pool of worker processes.

Each run is a child ``rsbench run`` process writing its own folder, so a crash stays in its
run, and the parent only schedules and displays. Children die with the parent (Linux
``PR_SET_PDEATHSIG``) and each run folder is locked while written, so a sweep killed with
SIGKILL and relaunched resumes every unfinished run from its checkpoint, once. Children run in
their own session, so a Ctrl-C reaches the sweep alone, which then interrupts each child once
(SIGINT: the child records the run as interrupted, its last checkpoint kept) and waits for it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from benchmark.floor import numerics
from benchmark.floor.errors import RsbenchError, UnknownNameError, unknown_name_message
from benchmark.harness.run_folder import CHECKPOINT, RUN_LOG, read_manifest
from benchmark.harness.runner import PlannedRun, RunSpec, plan, run_status
from envs import get_task
from methods import get_method

PROGRESS_PREFIX = "@@rsbench-progress "
MAX_SEEDS = 10_000
"""Most seeds one sweep takes (a range is checked before it is expanded)."""
MAX_RUNS = 20_000
"""Most runs one sweep plans (planning resolves and hashes each run's config, ~4 ms a run)."""
INTERRUPTED_EXITS = (130, -signal.SIGINT, -signal.SIGKILL)
"""Exit codes of a child stopped by _stop_workers (cli.main returns 130 on Ctrl-C)."""
STOP_GRACE_S = 10.0
"""Seconds an interrupted child gets to record its state before it is killed."""


def parse_seeds(text: str) -> list[int]:
    """Parses "0-4", "0,2,7" or "3" (and mixes, "0-2,5") into a sorted list of seeds.

    Raises:
        RsbenchError: unreadable, empty, or more than ``MAX_SEEDS`` seeds (counted before any
            range is expanded, so a typo like 0-100000000000 costs no memory).
    """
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
                _check_seed_count(text, hi - lo + 1)
                seeds.update(range(lo, hi + 1))
            else:
                seeds.add(int(part))
            _check_seed_count(text, len(seeds))
        except ValueError:
            raise RsbenchError(
                f"cannot read seeds '{text}': use a range like 0-4, a list like 0,2,7, or both"
            ) from None
    if not seeds:
        raise RsbenchError(f"no seeds in '{text}'")
    return sorted(seeds)


def _check_seed_count(text: str, count: int) -> None:
    if count > MAX_SEEDS:
        raise RsbenchError(f"--seeds '{text}' names at least {count:,} seeds; at most "
                           f"{MAX_SEEDS:,} are taken at a time: give fewer (e.g. 0-9), or split "
                           "the range over several sweeps")


def parse_names(text: str, known: Sequence[str], kind: str) -> list[str]:
    """Parses a comma list of names ("all" for every registered one), checking each.

    A name given twice counts once (first place kept): two runs must never share a folder.
    """
    if text.strip() == "all":
        return list(known)
    names = list(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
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
    state: str = "pending"  # pending, running, finished, skipped, failed, interrupted
    step: int = 0
    total: int = 0
    started: float = 0.0
    """time.monotonic() when its process (or Ray task) started."""
    first_step: int | None = None
    """Step of its first progress report since it started (None: none yet)."""
    first_at: float = 0.0
    """time.monotonic() of that first report."""
    last_at: float = 0.0
    """time.monotonic() of its latest report (the finished one included)."""
    disk_rate: float | None = None
    """Steps/s of a run found finished on disk, from its manifest's timestamps (one attempt)."""
    returncode: int | None = None
    error: str | None = None
    """Why a run failed when it was not its own exit code (a Ray worker lost, a locked folder)."""
    proc: subprocess.Popen | None = field(default=None, repr=False)
    show_profile: bool = False
    """Whether the label names the profile: set where one sweep holds runs of several
    (reproduce replays quick's and the budget study's seed 0 side by side)."""

    @property
    def label(self) -> str:
        spec = self.planned.spec
        name = f"{spec.task}/{spec.method}/seed{spec.seed}"
        return f"{self.planned.profile.name}/{name}" if self.show_profile else name

    @property
    def key(self) -> str:
        """The run's folder: unique in a sweep, where the label may not be (reproduce replays
        one task's runs of several profiles, e.g. quick's and the budget study's seed 0)."""
        return str(self.planned.run_dir)

    @property
    def method(self) -> str:
        return self.planned.spec.method

    def started_now(self) -> None:
        """Marks the run as running from now on (its rate is measured afresh)."""
        self.state, self.started, self.first_step = "running", time.monotonic(), None

    def report(self, state: str, step: int, total: int) -> None:
        """Takes one progress report of the run's child (``--progress jsonl``)."""
        now = time.monotonic()
        self.step, self.total, self.last_at = step, total, now
        if self.first_step is None:
            self.first_step, self.first_at = step, now
        if state == "skipped":
            self.state = "skipped"


class SweepInterrupted(Exception):
    """A sweep stopped by Ctrl-C (SIGINT) after its workers were stopped; holds its states."""

    def __init__(self, states: list[RunState]) -> None:
        super().__init__("interrupted")
        self.states = states


def initial_states(runs: list[PlannedRun]) -> list[RunState]:
    """Returns a state per planned run: finished ones "skipped" (with their rate if known)."""
    several = len({r.profile.name for r in runs}) > 1
    states = [RunState(r, total=r.config.run.total_steps, show_profile=several) for r in runs]
    for s in states:
        if run_status(s.planned) == "finished":
            s.state, s.step = "skipped", s.total
            s.disk_rate = _manifest_rate(s.planned.run_dir, s.total)
    return states


def _manifest_rate(run_dir: Path, steps: int) -> float | None:
    """Returns steps/s of a finished run from its manifest's created/finished timestamps.

    Only a run finished at its first attempt counts (a resumed one's "created" is its first
    start); the timestamps have whole seconds, so a run shorter than 2 s gives none.
    """
    try:
        m = read_manifest(run_dir)
        fmt = "%Y-%m-%dT%H:%M:%S%z"
        seconds = (datetime.strptime(m["finished"], fmt)
                   - datetime.strptime(m["created"], fmt)).total_seconds()
    except (KeyError, TypeError, ValueError, OSError, RsbenchError):
        return None
    if m.get("attempts") != 1 or seconds < 2:
        return None
    return steps / seconds


def plan_sweep(tasks: list[str], methods: list[str], seeds: list[int], profile: str,
               overrides: tuple[str, ...], results_root: Path | None,
               fm_models: tuple[tuple[str, str], ...] = (),
               only_supported: bool = False) -> list[PlannedRun]:
    """Plans every run (validating every config before anything starts).

    ``only_supported`` leaves out the (task, method) pairs whose method does not run on the
    task (``Method.supports``), as a sweep over ``all`` methods does; otherwise such a pair
    is an error. More than ``MAX_RUNS`` runs is refused before any is planned.
    """
    pairs = [(t, m) for t in tasks for m in methods
             if not only_supported or get_method(m).supports(get_task(t)) is None]
    if len(pairs) * len(seeds) > MAX_RUNS:
        raise RsbenchError(
            f"this sweep would plan {len(pairs) * len(seeds):,} runs ({len(pairs)} task-method "
            f"pairs x {len(seeds)} seeds); one sweep plans at most {MAX_RUNS:,}: split it by "
            "--tasks, --methods or --seeds")
    runs = [plan(RunSpec(profile, t, m, s, overrides, fm_models), results_root)
            for t, m in pairs for s in seeds]
    for run in runs:
        run_status(run)  # raises now if a folder belongs to another configuration
    return runs


def child_command(planned: PlannedRun, fm_mode: str | None) -> list[str]:
    """Returns the `rsbench run` command of one run of a sweep (progress as JSON lines)."""
    spec = planned.spec
    cmd = [sys.executable, "-m", "benchmark.cli.main", "run", "--task", spec.task,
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
    env = numerics.environment_for(run.planned.config.run.portable_numerics, {
        **os.environ, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads,
        "RSBENCH_PARENT_PID": str(os.getpid())})
    run.planned.run_dir.mkdir(parents=True, exist_ok=True)
    with open(run.planned.run_dir / RUN_LOG, "ab") as log:
        # A session of its own: a terminal's Ctrl-C reaches the sweep only, which then
        # interrupts each child once (_stop_workers), never twice mid-way through its cleanup.
        run.proc = subprocess.Popen(child_command(run.planned, fm_mode), stdout=subprocess.PIPE,
                                    stderr=log, env=env, text=True, start_new_session=True)
    run.started_now()
    threading.Thread(target=_read_progress, args=(run,), daemon=True).start()


def _read_progress(run: RunState) -> None:
    assert run.proc is not None and run.proc.stdout is not None
    for line in run.proc.stdout:
        if line.startswith(PROGRESS_PREFIX):
            msg = json.loads(line[len(PROGRESS_PREFIX):])
            run.report(msg["state"], msg["step"], msg["total"])


def _reap(run: RunState) -> bool:
    """Records the exit of a run's process; returns False while it is still running."""
    if run.proc is None:  # interrupted before its process started
        run.state = "pending"
        return True
    if run.proc.poll() is None:
        return False
    run.returncode = run.proc.returncode
    if run.returncode == 0:
        run.state = "skipped" if run.state == "skipped" else "finished"
        run.step = run.total
    else:
        run.state = "failed"
    return True


def run_local(runs: list[PlannedRun], workers: int, display,
              fm_mode: str | None = None) -> list[RunState]:
    """Runs the planned runs on ``workers`` child processes; returns their final states.

    Raises:
        SweepInterrupted: on Ctrl-C, once every child has stopped (runs still going are
            "interrupted"; their folders keep their last checkpoint).
    """
    states = initial_states(runs)
    pending = [s for s in states if s.state == "pending"]
    active: list[RunState] = []
    interrupted = False
    try:
        display.start(states)
        while pending or active:
            while pending and len(active) < workers:
                run = pending.pop(0)
                active.append(run)  # first: a Ctrl-C while it starts still finds it
                _start(run, fm_mode)
            time.sleep(0.1)
            active = [run for run in active if not _reap(run)]
            display.update(states)
    except KeyboardInterrupt:
        interrupted = True
        _stop_workers(active)
    finally:
        for run in active:
            if run.proc is not None and run.proc.poll() is None:
                run.proc.kill()
                run.proc.wait()
        display.stop(states)
    if interrupted:
        raise SweepInterrupted(states)
    return states


def _stop_workers(active: list[RunState]) -> None:
    """Interrupts every running child (SIGINT) and waits; kills those that take too long.

    A child interrupted so records its run as "interrupted" (runner.execute) and keeps its
    last checkpoint, which the next sweep resumes from; a killed one keeps it too, its
    manifest left "running". A second Ctrl-C kills the children at once.
    """
    for run in active:
        if run.proc is not None and run.proc.poll() is None:
            run.proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + STOP_GRACE_S
    try:
        for run in active:
            if run.proc is None:
                continue
            try:
                run.proc.wait(max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                run.proc.kill()
                run.proc.wait()
    except KeyboardInterrupt:
        for run in active:
            if run.proc is not None and run.proc.poll() is None:
                run.proc.kill()
                run.proc.wait()
    for run in active:
        _reap(run)
        if run.state == "failed" and run.returncode in INTERRUPTED_EXITS:
            run.state = "interrupted"  # stopped by us, not failed by itself


def interrupted_summary(states: list[RunState]) -> str:
    """Says what an interrupted sweep kept and how far each unfinished run got."""
    count = {name: sum(s.state == name for s in states)
             for name in ("finished", "skipped", "failed", "pending")}
    stopped = [s for s in states if s.state == "interrupted"]
    with_ckpt = sum((s.planned.run_dir / CHECKPOINT).exists() for s in stopped)
    kept = [f"{count['finished'] + count['skipped']} finished"
            + (f" ({count['skipped']} before this sweep)" if count["skipped"] else "")]
    if with_ckpt:
        kept.append(f"{with_ckpt} interrupted with a checkpoint (they resume from it)")
    if len(stopped) > with_ckpt:
        kept.append(f"{len(stopped) - with_ckpt} interrupted before their first checkpoint "
                    "(they start over)")
    if count["failed"]:
        kept.append(f"{count['failed']} failed")
    if count["pending"]:
        kept.append(f"{count['pending']} not started")
    return "kept: " + ", ".join(kept)


def log_tail(run_dir: Path, lines: int = 5) -> str:
    """Returns the last lines of a run's run.log (the child's stderr)."""
    path = Path(run_dir) / RUN_LOG
    if not path.exists():
        return ""
    text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    return "\n".join(text[-lines:])
