"""``rsbench reproduce``: re-run stored runs from the committed cassettes and compare.

For every finished run of a task under the results root, the run is planned again from its
manifest (profile, task, method, seed, overrides, FM models), which must give the same run
id, then trained again in a scratch folder with ``--fm-mode replay`` against an empty local
cache, so every model answer must come from ``results/cassettes/``. The new ``evals.csv`` is
compared byte for byte with the stored one; each run gets a verdict, and the command exits 1
on any difference, failure or changed configuration. A line is printed as each replay ends,
with its verdict; the scratch folder is removed at the end unless a run differs (then it is
kept for comparison and named) or ``--keep`` is given.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from benchmark.floor.errors import RsbenchError
from benchmark.harness.run_folder import EVALS, find_runs, read_manifest, run_path

if TYPE_CHECKING:
    from benchmark.harness.runner import PlannedRun


def stored_runs(root: Path, task: str, methods: list[str] | None = None,
                seeds: list[int] | None = None, profile: str | None = None) -> list[Path]:
    """Returns the finished run folders of ``task`` under ``root`` (any profile), optionally
    only those of some methods, seeds or one profile."""
    return find_runs(root, status="finished", task=task, method=methods, seed=seeds,
                     profile=profile)


def replan(run_dir: Path, work: Path) -> tuple[PlannedRun, str | None]:
    """Plans a stored run again into ``work``; returns (planned, problem or None)."""
    # Imported here so that building the CLI's parser does not import torch.
    from benchmark.harness.config import PROFILE_DIR
    from benchmark.harness.runner import RunSpec, plan

    m = read_manifest(run_dir)
    profile = m["profile"] if (PROFILE_DIR / f"{m['profile']}.toml").exists() else m[
        "profile_file"]
    spec = RunSpec(profile, m["task"], m["method"], m["seed"], tuple(m["overrides"]),
                   tuple(sorted(m.get("fm_models", {}).items())))
    out = run_path(work, m["profile"], m["task"], m["method"], m["seed"])
    planned = plan(spec, out=out)
    if planned.run_id != m["run_id"]:
        return planned, _why_not_replayable(planned, m)
    return planned, None


def _why_not_replayable(planned: PlannedRun, manifest: dict[str, Any]) -> str:
    """Says why a stored run's id differs from the id its spec gets in this tree."""
    from benchmark.harness.config import IDENTITY_SCHEMA

    commit = manifest.get("git", {}).get("commit", "?")
    at_commit = (f"replay it at the commit that made it: git worktree add "
                 f"../rsbench-{commit[:7]} {commit}, then run make reproduce there")
    schema = manifest.get("identity_schema", 1)
    if schema != IDENTITY_SCHEMA:
        return (f"it is an older run: its id was made under run-id schema {schema} (flat "
                f"method configs), this tree's is {IDENTITY_SCHEMA} (configs built from "
                f"parts, benchmark/harness/config.py IDENTITY_SCHEMA); {at_commit}")
    learner, ours = manifest.get("learner_version"), planned.config.identity().get("learner")
    if learner is not None and ours != learner:
        return (f"it was trained by learner version {learner}, and this tree's is "
                f"{ours} (methods/core/sac.py "
                f"LEARNER_VERSION), whose numbers differ by float rounding; {at_commit}")
    return (f"its configuration resolves differently now (run id {planned.run_id}, stored "
            f"{manifest['run_id']}): the profile or a method's defaults changed")


def verdict(stored: Path, replayed: Path) -> str | None:
    """Returns None when the evaluations match, else what differs."""
    new = replayed / EVALS
    if not new.exists():
        return f"the replay wrote no {EVALS}"
    a, b = (stored / EVALS).read_text().splitlines(), new.read_text().splitlines()
    if a == b:
        return None
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"{EVALS} line {i + 1}: stored '{x}', replayed '{y}'"
    return f"{EVALS} has {len(a)} lines stored, {len(b)} replayed"


def cmd_reproduce(args: argparse.Namespace) -> int:
    from benchmark.harness.progress import PlainDisplay
    from benchmark.harness.sweep import SweepInterrupted, log_tail, parse_seeds, run_local

    if args.workers < 1:
        raise RsbenchError(f"--workers must be >= 1, got {args.workers}")
    methods = args.methods.split(",") if args.methods else None
    seeds = parse_seeds(args.seeds) if args.seeds else None
    runs = stored_runs(args.results, args.task, methods, seeds, args.profile)
    if not runs:
        of = f" at profile '{args.profile}'" if args.profile else ""
        raise RsbenchError(f"no finished runs of task '{args.task}'{of} under {args.results}")
    scratch = args.work is None  # a folder of our own, removed unless asked or needed
    work = Path(args.work or tempfile.mkdtemp(prefix="rsbench-reproduce-"))
    # An empty local cache: every answer a replay needs must come from the cassettes.
    os.environ["RSBENCH_FM_CACHE"] = str(work / "fm-cache")
    if args.cassettes:
        os.environ["RSBENCH_CASSETTES"] = str(args.cassettes)
    planned, failures = [], {}
    for run_dir in runs:
        p, problem = replan(run_dir, work)
        if problem:
            failures[run_dir] = problem
        else:
            planned.append((run_dir, p))
    print(f"reproducing {len(planned)} of {len(runs)} stored {args.task} runs in {work} "
          f"(--fm-mode replay, empty local cache)", flush=True)
    stored_of = {p.run_dir: run_dir for run_dir, p in planned}

    def judge(state) -> str:
        """Returns the verdict of a replay that has just ended (printed on its line)."""
        run_dir = stored_of[state.planned.run_dir]
        if state.state == "interrupted":
            return ""
        if state.state != "failed":
            diff = verdict(run_dir, state.planned.run_dir)
        else:
            diff = "the replay failed: " + log_tail(state.planned.run_dir).replace("\n", " | ")
        if diff:
            failures[run_dir] = diff
        return f"DIFFERS: {diff}" if diff else f"same as {run_dir}"

    display = PlainDisplay(args.workers, describe=judge)
    try:
        run_local([p for _, p in planned], args.workers, display, "replay")
    except SweepInterrupted as stop:
        done = sum(s.state in ("finished", "skipped", "failed") for s in stop.states)
        print(f"interrupted after {done} of {len(planned)} replays; "
              + _tidy(work, scratch, args.keep, keep_reason=None), file=sys.stderr)
        return 130
    for run_dir in runs:
        print(f"{'DIFFERS' if run_dir in failures else 'same   '}  {run_dir}"
              + (f": {failures[run_dir]}" if run_dir in failures else ""))
    print(f"{len(runs) - len(failures)} of {len(runs)} runs reproduced their {EVALS} exactly")
    print(_tidy(work, scratch, args.keep, "to compare" if failures else None))
    return 1 if failures else 0


def _tidy(work: Path, scratch: bool, keep: bool, keep_reason: str | None) -> str:
    """Removes the scratch folder unless it is the user's, asked for, or needed; says which."""
    if not scratch:
        return f"the replays are in {work} (--work)"
    if keep or keep_reason:
        why = f"{keep_reason}; " if keep_reason and not keep else ""
        return (f"the replays are kept in {work} ({why}each run's run.log and evals.csv); "
                "remove it when done")
    shutil.rmtree(work, ignore_errors=True)
    return f"removed the scratch folder {work} (--keep keeps it)"

