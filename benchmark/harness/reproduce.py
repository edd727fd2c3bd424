"""``rsbench reproduce``: re-run stored runs from the committed cassettes and compare.

For every finished run of a task under the results root, the run is planned again from its
manifest (profile, task, method, seed, overrides, FM models), which must give the same run
id, then trained again in a scratch folder with ``--fm-mode replay`` against an empty local
cache, so every model answer must come from ``results/cassettes/``. The replay is compared
with the stored run in ``COMPARED`` order (``train.csv`` rows, ``evals.csv`` lines, the files
under ``reward_versions/``, the FM requests' keys and frames), naming the first difference of
each kind, the earliest first. A failed replay is compared up to where it stopped: a
difference before the failure is the verdict, the failure (a cassette miss, typically) its
consequence. On a difference, the manifests' numerics, CPUs, packages and commits name the
likely cause. A line is printed as each replay ends, with its verdict; the command exits 1 on
any difference, failure or changed configuration. The scratch folder is removed at the end
unless a run differs (then it is kept and named) or ``--keep`` is given.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from benchmark.floor.errors import RsbenchError
from benchmark.floor.numerics import mismatch_cause
from benchmark.floor.runlog import EVALS, REWARD_VERSIONS, TRAIN, read_events
from benchmark.harness.run_folder import (
    STUDY_PROFILES,
    find_runs,
    is_temporary,
    read_manifest,
    run_path,
)

if TYPE_CHECKING:
    from benchmark.harness.runner import PlannedRun
    from benchmark.harness.sweep import RunState

REWARD_PROGRAMS = "reward programs"
"""The kind of difference found under a run's ``reward_versions/``."""
FM_REQUESTS = "FM requests"
"""The kind of difference found in the ``fm_call`` events' keys."""
COMPARED = (TRAIN, EVALS, REWARD_PROGRAMS, FM_REQUESTS)
"""What a replay must match, in the order it is compared and its differences are named."""
SHORT_KEY = 12
"""Hex digits of a cache or frame key shown in a verdict (enough to tell them apart)."""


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
        return (f"it is an older run: its id was made under run-id schema {schema}, this "
                f"tree's is {IDENTITY_SCHEMA} (benchmark/harness/config.py IDENTITY_SCHEMA "
                f"says what each schema hashes); {at_commit}")
    learner, ours = manifest.get("learner_version"), planned.config.identity().get("learner")
    if learner is not None and ours != learner:
        return (f"it was trained by learner version {learner}, and this tree's is "
                f"{ours} (methods/core/sac.py "
                f"LEARNER_VERSION), whose numbers differ by float rounding; {at_commit}")
    return (f"its configuration resolves differently now (run id {planned.run_id}, stored "
            f"{manifest['run_id']}): the profile or a method's defaults changed")


@dataclass(frozen=True)
class Divergence:
    """The first difference of one kind between a stored run and its replay."""

    kind: str
    """What differs: one of ``COMPARED``."""
    step: int | None
    """The environment step where it shows; None where no step is tied to it (a header)."""
    detail: str
    """What differs, without the kind: the part in "diverged at step S (kind, detail)"."""
    text: str
    """The whole sentence, as a verdict names it."""


def _step(text: Any) -> int | None:
    """Reads a logged step; None when it is not a whole number (a damaged row)."""
    try:
        return int(text)
    except (TypeError, ValueError):
        return None


def _earliest(*steps: int | None) -> int | None:
    """Returns the smallest of the steps that are known (None when none is)."""
    known = [s for s in steps if s is not None]
    return min(known) if known else None


def _lines(path: Path, prefix: bool) -> list[str] | None:
    """Returns a log's lines (None: no file); a prefix drops a last line left half written."""
    if not path.is_file():
        return None
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.splitlines()
    if prefix and lines and not text.endswith("\n"):
        lines.pop()
    return lines


def _distinct(a: str, b: str) -> tuple[str, str]:
    """Shows two differing numbers with the fewest digits (at least 4) that tell them apart."""
    try:
        x, y = float(a), float(b)
    except ValueError:
        return a, b
    for digits in range(4, 18):
        shown = f"{x:.{digits}g}", f"{y:.{digits}g}"
        if shown[0] != shown[1]:
            return shown
    return a, b  # equal as floats, different as text ("1.0" and "1")


def _missing(kind: str, what: str) -> Divergence:
    text = f"the replay wrote no {what}"
    return Divergence(kind, None, text, text)


def compare_train(stored: Path, replayed: Path, prefix: bool = False) -> Divergence | None:
    """Returns the first row of ``train.csv`` where a replay differs from the stored run
    (``prefix``: the replay failed, so rows up to its last are compared, and fewer is fine)."""
    a = list(csv.reader(_lines(stored / TRAIN, False) or []))
    lines = _lines(replayed / TRAIN, prefix)
    if lines is None:
        return None if prefix else _missing(TRAIN, TRAIN)
    b = list(csv.reader(lines))
    if b and a[:1] != b[:1]:
        detail = f"its header is {','.join(b[0])}, stored {','.join(a[0]) if a else 'none'}"
        return Divergence(TRAIN, None, detail, f"{TRAIN} differs: {detail}")
    for x, y in zip(a[1:], b[1:]):
        if x != y:
            step = _earliest(_step(x[0]), _step(y[0]))
            if x[:2] == y[:2] and len(x) == len(y) == 3:
                shown = _distinct(x[2], y[2])
                detail = f"{x[1]}: stored {shown[0]}, replayed {shown[1]}"
            else:
                detail = f"stored row '{','.join(x)}', replayed '{','.join(y)}'"
            return Divergence(TRAIN, step, detail, f"{TRAIN} diverges at step {step} ({detail})")
    if len(b) > len(a) or (len(b) < len(a) and not prefix):
        row = (b if len(b) > len(a) else a)[min(len(a), len(b))]
        detail = (f"the replay goes on past the stored run's last row, with {row[1]}"
                  if len(b) > len(a) else
                  f"the replay's rows end; the stored run goes on with {row[1]}")
        step = _step(row[0])
        return Divergence(TRAIN, step, detail, f"{TRAIN} diverges at step {step} ({detail})")
    return None


def compare_evals(stored: Path, replayed: Path, prefix: bool = False) -> Divergence | None:
    """Returns the first line of ``evals.csv`` where a replay differs (``prefix``: as above)."""
    a = _lines(stored / EVALS, False) or []
    b = _lines(replayed / EVALS, prefix)
    if b is None:
        return None if prefix else _missing(EVALS, EVALS)
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            step = None if i == 0 else _earliest(_step(x.split(",")[0]), _step(y.split(",")[0]))
            detail = f"line {i + 1}: stored '{x}', replayed '{y}'"
            return Divergence(EVALS, step, detail, f"{EVALS} {detail}")
    if len(b) > len(a) or (len(b) < len(a) and not prefix):
        step = _step((b if len(b) > len(a) else a)[min(len(a), len(b))].split(",")[0])
        detail = f"{len(a)} lines stored, {len(b)} replayed"
        return Divergence(EVALS, step, detail, f"{EVALS} has {detail}")
    return None


def _files(folder: Path) -> set[str]:
    """Returns the paths (relative, POSIX) of the complete files under a folder."""
    if not folder.is_dir():
        return set()
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")
            if p.is_file() and not is_temporary(p.name)}


def _program_steps(*runs: Path) -> dict[str, int]:
    """Maps each reward program's file to its attempt's step (the first run naming it wins)."""
    steps: dict[str, int] = {}
    for run in reversed(runs):
        steps.update({e["file"]: e["step"] for e in read_events(run, "reward_attempt")
                      if "file" in e and "step" in e})
    return steps


def _attempt_of(a: bytes, b: bytes) -> tuple[int, str | None]:
    """Returns the first differing line (1-based) of two attempts.jsonl and the program
    file its record names (None where neither record can be read)."""
    x, y = a.decode(errors="replace").splitlines(), b.decode(errors="replace").splitlines()
    i = next((i for i, (p, q) in enumerate(zip(x, y)) if p != q), min(len(x), len(y)))
    for line in (x[i:i + 1] + y[i:i + 1]):
        try:
            return i + 1, json.loads(line)["file"]
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return i + 1, None


def compare_reward_programs(stored: Path, replayed: Path,
                            prefix: bool = False) -> Divergence | None:
    """Returns the first file under ``reward_versions/`` (sorted by name) that differs, is
    missing from the replay or is the replay's alone (``prefix``: a failed replay may lack
    files, or hold the start of one, and still agree)."""
    a_dir, b_dir = stored / REWARD_VERSIONS, replayed / REWARD_VERSIONS
    steps = _program_steps(stored, replayed)
    for name in sorted(_files(a_dir) | _files(b_dir)):
        x, y = a_dir / name, b_dir / name
        step = steps.get(name)
        at = f" (step {step})" if step is not None else ""
        if not y.exists():
            if prefix:
                continue
            detail = f"{name}{at} is missing from the replay"
        elif not x.exists():
            detail = f"{name}{at} was written by the replay alone"
        else:
            old, new = x.read_bytes(), y.read_bytes()
            if old == new or (prefix and old.startswith(new)):
                continue
            detail = f"{name}{at} differs"
            if name.endswith(".jsonl"):  # the index of attempts: name the attempt
                line, program = _attempt_of(old, new)
                step = steps.get(program or "")
                at = f", step {step}" if step is not None else ""
                detail = f"{name} differs at line {line}"
                if program:
                    detail += f" ({program}{at})"
        return Divergence(REWARD_PROGRAMS, step, detail, f"{REWARD_VERSIONS}/{detail}")
    return None


def _short(key: Any) -> str:
    """Returns the start of a key, as a verdict shows it."""
    return str(key)[:SHORT_KEY]


def _why_another(x: dict[str, Any], y: dict[str, Any]) -> str:
    """Says how a replay's FM request differs from the recorded one: its first differing
    frame where both list their frames, else the two keys."""
    old, new = x.get("images"), y.get("images")
    keys = f"recorded key {_short(x.get('key'))}, asked {_short(y.get('key'))}"
    if not isinstance(old, list) or not isinstance(new, list):
        return keys
    for i, (p, q) in enumerate(zip(old, new), start=1):
        if p != q:
            return f"its frame {i} differs (recorded {_short(p)}, asked {_short(q)})"
    if len(old) != len(new):
        return f"it attaches {len(new)} frames, the recorded one {len(old)}"
    return f"its frames match, its text or parameters differ ({keys})"


def compare_fm_requests(stored: Path, replayed: Path,
                        prefix: bool = False) -> Divergence | None:
    """Returns the first FM call (numbered from 1, in ``events.jsonl`` order) whose request
    key differs between the stored run and its replay (``prefix``: as in ``compare_train``)."""
    a, b = read_events(stored, "fm_call"), read_events(replayed, "fm_call")
    for i, (x, y) in enumerate(zip(a, b), start=1):
        if x.get("key") != y.get("key"):
            where = f"{x.get('role')}, step {x.get('step')}"
            if (y.get("role"), y.get("step")) != (x.get("role"), x.get("step")):
                where += f"; replayed: {y.get('role')}, step {y.get('step')}"
            why = _why_another(x, y)
            return Divergence(FM_REQUESTS, _earliest(x.get("step"), y.get("step")),
                              f"call {i} ({x.get('role')}) asks another request: {why}",
                              f"FM call {i} ({where}) asks another request: {why}")
    if len(b) > len(a) or (len(b) < len(a) and not prefix):
        event = (b if len(b) > len(a) else a)[min(len(a), len(b))]
        n, role, step = min(len(a), len(b)) + 1, event.get("role"), event.get("step")
        what = (f"was asked by the replay alone (the stored run made {len(a)})"
                if len(b) > len(a) else f"was never asked (the replay made {len(b)} of "
                                        f"{len(a)})")
        return Divergence(FM_REQUESTS, step, f"call {n} ({role}) {what}",
                          f"FM call {n} ({role}, step {step}) {what}")
    return None


def compare_run(stored: Path, replayed: Path, prefix: bool = False) -> list[Divergence]:
    """Returns the first difference of each kind, in the order of ``COMPARED``."""
    found = (compare(stored, replayed, prefix) for compare in (
        compare_train, compare_evals, compare_reward_programs, compare_fm_requests))
    return [d for d in found if d is not None]


def first_divergence(found: list[Divergence]) -> Divergence | None:
    """Returns the difference at the earliest step (those without a step last; on a tie,
    the first in ``COMPARED`` order, as ``found`` lists them)."""
    return min(found, key=lambda d: (d.step is None, d.step or 0), default=None)


def _manifest_of(run_dir: Path) -> dict[str, Any] | None:
    """Returns a run folder's manifest; None where a failed replay left none (or a bad one)."""
    try:
        return read_manifest(run_dir)
    except RsbenchError:
        return None


def _code_differences(stored: dict[str, Any], replay: dict[str, Any]) -> list[str]:
    """Names the package versions and git commit that differ between two manifests."""
    old, new = stored.get("versions") or {}, replay.get("versions") or {}
    found = [f"{name} {old.get(name, 'absent')} recorded, {new.get(name, 'absent')} replayed"
             for name in sorted(set(old) | set(new)) if old.get(name) != new.get(name)]
    commits = [(m.get("git") or {}).get("commit") for m in (stored, replay)]
    if commits[0] != commits[1]:
        found.append(f"git commit {_short(commits[0])} recorded, {_short(commits[1])} replayed")
    dirty = [whose for whose, m in (("the stored run's", stored), ("the replay's", replay))
             if (m.get("git") or {}).get("dirty")]
    if dirty:
        trees = "trees" if len(dirty) > 1 else "tree"
        found.append(f"{' and '.join(dirty)} {trees} had uncommitted changes")
    return found


def likely_cause(stored: dict[str, Any], replay: dict[str, Any] | None) -> str | None:
    """Says what most likely made a replay differ: the numerics or CPU
    (``numerics.mismatch_cause``), else the packages or the commit; None without a replay
    manifest to compare with."""
    if replay is None:
        return None
    cause = mismatch_cause(stored.get("numerics"), (stored.get("machine") or {}).get("cpu"),
                           replay.get("numerics") or {},
                           (replay.get("machine") or {}).get("cpu"))
    if cause:
        return f"likely cause: {cause}"
    text = "the numerics and the CPU's vector level match, so the code or a package differs"
    code = _code_differences(stored, replay)
    if code:
        return f"{text}: {'; '.join(code)}"
    return (f"{text} (yet the package versions and the git commit are the same: look for a "
            "package the manifest does not list, or a stored file edited by hand)")


def _last_step(run_dir: Path) -> int | None:
    """Returns the last step a run logged (its last train.csv row or event), None if none."""
    rows = _lines(run_dir / TRAIN, True) or []
    events = read_events(run_dir)
    steps = (_step(rows[-1].split(",")[0]) if len(rows) > 1 else None,
             _step(events[-1].get("step")) if events else None)
    known = [s for s in steps if s is not None]
    return max(known) if known else None


def _failure(replayed: Path) -> tuple[str, int | None, str]:
    """Returns how a failed replay ended ("missed the cassette at step S", "failed at step S
    (error)"), that step, and its log tail (the manifest's error where it has no run.log)."""
    # Imported here: sweep imports every task and method (torch), which the CLI's parser must not.
    from benchmark.harness.sweep import log_tail

    error = str((_manifest_of(replayed) or {}).get("error") or "")
    tail = log_tail(replayed).replace("\n", " | ") or error.replace("\n", " | ")
    said = re.search(r"\bat step (\d+)", error)
    step = int(said[1]) if said else _last_step(replayed)
    at = f" at step {step}" if step is not None else ""
    # FMReplayMiss: the gateway met a request no cassette holds (fm/gateway.py).
    if "FMReplayMiss" in error or "replay miss" in (error + tail):
        return f"missed the cassette{at}", step, tail
    return f"failed{at} ({error.splitlines()[0] if error else 'see its run.log'})", step, tail


def _diverged_then_failed(first: Divergence, replayed: Path) -> str:
    """Says where a failed replay diverged and how it then ended."""
    ended, step, _ = _failure(replayed)
    at = f" at step {first.step}" if first.step is not None else ""
    if first.step is not None and step is not None and first.step < step:
        why = "a consequence of the divergence"
    else:  # no step between them: the failure may have a cause of its own
        why = "at the step it diverged (see its run.log for whether it follows from it)"
    return f"diverged{at} ({first.kind}, {first.detail}); the replay then {ended}, {why}"


def verdict(stored: Path, replayed: Path, failed: bool = False) -> str | None:
    """Returns None when a replay matches its stored run in everything compared, else what
    differs first, the first difference of each other kind, and the likely cause.

    Args:
        stored: the stored run's folder.
        replayed: the replay's folder.
        failed: the replay's process exited non-zero (a manifest saying "failed" counts too).
    """
    manifest = _manifest_of(replayed)
    failed = failed or (manifest or {}).get("status") == "failed"
    found = compare_run(stored, replayed, prefix=failed)
    first = first_divergence(found)
    if first is None and failed:
        return "the replay failed: " + (_failure(replayed)[2] or "it left no log or error")
    if first is None:
        return None
    parts = [_diverged_then_failed(first, replayed) if failed else first.text]
    others = [d.text for d in found if d is not first]
    if others:
        parts.append("also " + "; ".join(others))
    cause = likely_cause(read_manifest(stored), manifest)
    return "; ".join(parts + ([cause] if cause else []))


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Runs ``rsbench reproduce``; returns 0 when every run reproduced, 1 on any difference,
    130 when interrupted."""
    from benchmark.harness.progress import PlainDisplay
    from benchmark.harness.sweep import SweepInterrupted, parse_seeds, run_local

    if args.workers < 1:
        raise RsbenchError(f"--workers must be >= 1, got {args.workers}")
    methods = args.methods.split(",") if args.methods else None
    seeds = parse_seeds(args.seeds) if args.seeds else None
    runs = stored_runs(args.results, args.task, methods, seeds, args.profile)
    studies: list[Path] = []
    if args.profile is None:  # the reference runs; a study's are replayed by naming it
        studies = [r for r in runs if read_manifest(r)["profile"] in STUDY_PROFILES]
        runs = [r for r in runs if r not in studies]
    if not runs:
        of = f" at profile '{args.profile}'" if args.profile else ""
        but = (f" but {len(studies)} of the study profiles ({', '.join(STUDY_PROFILES)}): "
               "--profile names one" if studies else "")
        raise RsbenchError(f"no finished runs of task '{args.task}'{of} under "
                           f"{args.results}{but}")
    if studies:
        print(f"leaving out {len(studies)} run(s) of the study profiles "
              f"({', '.join(STUDY_PROFILES)}), made at their studies' commits: --profile "
              "names one to replay its runs", flush=True)
    scratch = args.work is None  # a folder of our own, removed unless asked or needed
    work = Path(args.work or tempfile.mkdtemp(prefix="rsbench-reproduce-"))
    # An empty local cache: every answer a replay needs must come from the cassettes.
    os.environ["RSBENCH_FM_CACHE"] = str(work / "fm-cache")
    if args.cassettes:
        os.environ["RSBENCH_CASSETTES"] = str(args.cassettes)
    failures: dict[Path, str] = {}  # replayed, and it differs or failed
    not_replayed: dict[Path, str] = {}  # this tree cannot replay it (why, and where it can)
    planned: list[tuple[Path, PlannedRun]] = []
    for run_dir in runs:
        p, problem = replan(run_dir, work)
        if problem:
            not_replayed[run_dir] = problem
        else:
            planned.append((run_dir, p))
    print(f"reproducing {len(planned)} of {len(runs)} stored {args.task} runs in {work} "
          f"(--fm-mode replay, empty local cache)", flush=True)
    stored_of = {p.run_dir: run_dir for run_dir, p in planned}

    def judge(state: RunState) -> str:
        """Returns the verdict of a replay that has just ended (printed on its line)."""
        run_dir = stored_of[state.planned.run_dir]
        if state.state == "interrupted":
            return ""
        diff = verdict(run_dir, state.planned.run_dir, failed=state.state == "failed")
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
        if run_dir in not_replayed:
            print(f"NOT REPLAYED  {run_dir}: {not_replayed[run_dir]}")
        else:
            print(f"{'DIFFERS' if run_dir in failures else 'same   '}  {run_dir}"
                  + (f": {failures[run_dir]}" if run_dir in failures else ""))
    exact = len(runs) - len(failures) - len(not_replayed)
    print(f"{exact} of {len(runs)} runs reproduced exactly "
          f"({', '.join(COMPARED)})")
    if not_replayed:
        print(f"{len(not_replayed)} not replayed in this tree (each line says why, and where "
              "it replays)")
    print(_tidy(work, scratch, args.keep, "to compare" if failures else None))
    return 1 if failures or not_replayed else 0


def _tidy(work: Path, scratch: bool, keep: bool, keep_reason: str | None) -> str:
    """Removes the scratch folder unless it is the user's, asked for, or needed; says which."""
    if not scratch:
        return f"the replays are in {work} (--work)"
    if keep or keep_reason:
        why = f"{keep_reason}; " if keep_reason and not keep else ""
        return (f"the replays are kept in {work} ({why}each run's run.log and logs beside it); "
                "remove it when done")
    shutil.rmtree(work, ignore_errors=True)
    return f"removed the scratch folder {work} (--keep keeps it)"

