"""``rsbench run`` and ``rsbench sweep``: one run, or every (task, method, seed) of a grid."""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import shlex
import signal
import sys
from collections.abc import Callable

from benchmark.cli.parsers import cli_models
from benchmark.floor import numerics
from benchmark.floor.errors import RsbenchError
from benchmark.harness.progress import make_display
from benchmark.harness.ray_sweep import RayOptions, run_ray
from benchmark.harness.results import final_success, load_manifests, load_results, markdown_table
from benchmark.harness.runner import RunSpec, execute, plan
from benchmark.harness.sweep import (
    PROGRESS_PREFIX,
    SweepInterrupted,
    interrupted_summary,
    log_tail,
    parse_names,
    parse_seeds,
    plan_sweep,
    run_local,
)
from envs import TASKS
from methods import METHODS


def _die_with_parent() -> None:
    """In a sweep worker, asks Linux to SIGKILL this process when the sweep process dies."""
    parent = os.environ.get("RSBENCH_PARENT_PID")
    if not parent or not sys.platform.startswith("linux"):
        return
    pr_set_pdeathsig = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    if os.getppid() != int(parent):  # the parent died before prctl took effect
        raise SystemExit(1)


def _progress_printer(mode: str) -> Callable[[str, int, int], None] | None:
    def jsonl(state: str, step: int, total: int) -> None:
        msg = json.dumps({"state": state, "step": step, "total": total})
        print(PROGRESS_PREFIX + msg, flush=True)

    def text(state: str, step: int, total: int) -> None:
        print(f"{state}: {step}/{total} steps", file=sys.stderr, flush=True)

    return {"jsonl": jsonl, "text": text, "none": None}[mode]


def cmd_run(args: argparse.Namespace) -> int:
    _die_with_parent()
    spec = RunSpec(args.profile, args.task, args.method, args.seed, tuple(args.set or ()),
                   tuple(sorted(cli_models(args).items())))
    planned = plan(spec, args.results, args.out)
    portable = planned.config.run.portable_numerics
    if getattr(args, "own_process", False) and numerics.problem(portable):
        numerics.restart_in(portable)  # the libraries have loaded in the other mode
    manifest = execute(planned, _progress_printer(args.progress), args.fm_mode)
    final = manifest.get("final", {})
    if args.progress != "jsonl":
        held = final.get("latency_aware_success")
        aware = "" if held is None else f", latency-aware {held:.3f}"
        print(f"{planned.run_dir}: {manifest.get('status')}, final success "
              f"{final.get('success_rate', float('nan')):.3f}{aware} at step {final.get('step')}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    _check_executor_options(args)
    seeds = parse_seeds(args.seeds)
    tasks = parse_names(args.tasks, TASKS.names(), "task")
    methods = parse_names(args.methods, METHODS.names(), "method")
    runs = plan_sweep(tasks, methods, seeds, args.profile, tuple(args.set or ()), args.results,
                      tuple(sorted(cli_models(args).items())),
                      only_supported=args.methods.strip() == "all")
    try:
        if args.executor == "ray":
            options = RayOptions(args.ray_address, args.ray_cpus, args.ray_gpus,
                                 args.ray_retries, args.ray_sync_s, args.workers)
            states = run_ray(runs, lambda slots: make_display(slots, args.plain), args.fm_mode,
                             options)
        else:
            workers = args.workers or 1
            states = run_local(runs, workers, make_display(workers, args.plain), args.fm_mode)
    except SweepInterrupted as stop:
        again = shlex.join(["rsbench", *sys.argv[1:]]) if sys.argv[1:2] == ["sweep"] else \
            "the same rsbench sweep command"
        print(f"\ninterrupted: every worker stopped; {interrupted_summary(stop.states)}.\n"
              f"To resume, run the same command again: {again}", file=sys.stderr)
        return 130
    failed = [s for s in states if s.state == "failed"]
    dirs = [s.planned.run_dir for s in states]
    table = final_success(load_results(dirs), load_manifests(dirs))
    print("\nfinal success per task and method (eval/success_rate at the last evaluation):")
    print(markdown_table(table))
    if failed:
        print(f"\n{len(failed)} of {len(states)} runs failed:", file=sys.stderr)
        for s in failed:
            why = s.error or f"exit {s.returncode}"
            print(f"- {s.label} ({why}), {s.planned.run_dir}/run.log:", file=sys.stderr)
            print("    " + log_tail(s.planned.run_dir).replace("\n", "\n    "), file=sys.stderr)
        return 1
    return 0


def _check_executor_options(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:
        raise RsbenchError(f"--workers must be >= 1, got {args.workers}")
    ray_given = [f"--{name.replace('_', '-')}" for name in ("ray_address", "ray_cpus", "ray_gpus")
                 if getattr(args, name) is not None]
    if args.executor == "local" and ray_given:
        raise RsbenchError(f"{', '.join(ray_given)} needs --executor ray")
    if args.executor == "ray" and args.ray_address and args.workers is not None:
        raise RsbenchError("--workers sizes the local pool or a local Ray instance; on a cluster "
                           "(--ray-address) its resources decide how many runs run at once: "
                           "leave out --workers, or set --ray-cpus per run")
    for name in ("ray_cpus", "ray_gpus", "ray_sync_s"):
        if getattr(args, name) is not None and getattr(args, name) < 0:
            raise RsbenchError(f"--{name.replace('_', '-')} must be >= 0")
    if args.ray_retries < 0:
        raise RsbenchError(f"--ray-retries must be >= 0, got {args.ray_retries}")
